"""``python -m vmtest``: the SocketCAN VM from the command line.

    python -m vmtest                      fetch what is missing, boot, run the inner suite
    python -m vmtest run -- -k flood -x   ... passing extra arguments to the inner pytest
    python -m vmtest fetch [--refresh]    only fetch and build (CI cache warm-up)
    python -m vmtest list                 the inner tests

Exit status: the inner pytest's, or 2 when the VM could not be prepared or booted.
"""
from __future__ import annotations

import argparse
import sys
import time

from . import VMError, initramfs, machine, packages, suite


def _log(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m vmtest", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd")
    r = sub.add_parser("run", help="boot the VM and run the inner suite (default)")
    r.add_argument("--accel", choices=machine.ACCELS, help=f"default: ${machine.ACCEL_ENV} or auto")
    r.add_argument("--results", metavar="DIR", help="where the VM writes (default: a temp dir)")
    r.add_argument("--timeout", type=float, metavar="S", help="whole VM run (default 1500 s)")
    r.add_argument("pytest_args", nargs="*", help="after --: extra inner pytest arguments")
    f = sub.add_parser("fetch", help="fetch packages, build the initramfs, probe KVM")
    f.add_argument("--refresh", action="store_true", help="look for a newer kernel package")
    sub.add_parser("list", help="list the inner tests")
    args = p.parse_args(argv)
    try:
        if args.cmd == "fetch":
            t0 = time.monotonic()
            kit = packages.ensure_kit(_log, refresh=args.refresh)
            initrd = initramfs.build(kit)
            accel, why = machine.choose_accel(kit, initrd, None, _log)
            print(f"{kit.describe()}\ninitramfs {initrd}\naccelerator {accel}: {why}\n"
                  f"cache {kit.cache} ready in {time.monotonic() - t0:.1f} s")
            return 0
        if args.cmd == "list":
            print("\n".join(suite.inner_test_ids()))
            return 0
        run = suite.run(getattr(args, "results", None), getattr(args, "accel", None),
                        getattr(args, "pytest_args", ()), log=_log,
                        timeout_s=getattr(args, "timeout", None))
    except VMError as err:
        print(f"vmtest: {err}", file=sys.stderr)
        return 2
    print(run.pytest_tail(60))
    print(run.summary())
    return run.pytest_rc


if __name__ == "__main__":
    sys.exit(main())
