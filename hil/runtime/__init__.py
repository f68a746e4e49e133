"""Who owns time: the real-time loops, the session runner around them, the rig process,
the lock-step session, the offline loop, clocks, the process's real-time setup."""
