"""The command line of a module generated from the DBC (``drivers.tools.gen_facts``,
``drivers.tools.gen_frames``): write it, or with ``--check`` say whether it is up to date."""
from __future__ import annotations

import argparse
from pathlib import Path
from typing import Callable

from drivers.protocol import Protocol, load_protocol


def main(argv, prog: str, doc: str, target: Path, render: Callable[[Protocol], str]) -> int:
    ap = argparse.ArgumentParser(prog=f"python -m {prog}", description=doc,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--check", action="store_true", help="only say whether it is up to date")
    a = ap.parse_args(argv)
    text = render(load_protocol())
    if a.check:
        same = target.exists() and target.read_text() == text
        print(f"{target}: {'up to date' if same else f'OUT OF DATE: run python -m {prog}'}")
        return 0 if same else 1
    target.write_text(text)
    print(f"wrote {target}")
    return 0
