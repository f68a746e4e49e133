"""A throwaway qemu VM with Debian's kernel, to test the SocketCAN path on a real Linux CAN
stack on machines whose own kernel has none (docs/socketcan.md).

    packages    fetch and cache what the VM needs (Debian .debs, unpacked; qemu itself)
    initramfs   a busybox initramfs that loads the CAN and 9p modules and brings up vcan0
    machine     boot qemu (TCG, or KVM when a probe boot shows it works), watch the console
    suite       run the socketcan-marked tests inside, on the host's own Python, collect
                their JUnit results through a writable 9p share

``python -m vmtest`` runs the inner suite from the command line; ``tests/test_socketcan_vm.py``
runs it once per pytest session and turns each inner test into a host test.

Every failure to get or start the VM raises :class:`VMError` with what was tried and what
to do: the tests that use the VM fail loudly, they are never skipped.
"""
from __future__ import annotations


class VMError(RuntimeError):
    """The VM could not be prepared, booted or run; the message says why and what to do."""
