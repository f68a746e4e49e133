"""Software in the loop: the C rig firmware (rig_firmware/) as the bench's rig, its pins on
a link to the simulated hardware (docs/firmware.md, "Running your firmware against the
bridge")."""
