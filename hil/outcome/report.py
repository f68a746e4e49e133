"""Plain-text tables for the terminal and the files a run writes (JSON, CSV), and the
order a command ends in (:func:`deliver`): the verdict printed, then the files written."""
from __future__ import annotations

import csv
import json
import math
import os
import sys
from collections.abc import Callable, Iterable


def plural(n: int, noun: str, nouns: str | None = None) -> str:
    """``1 run``, ``2 runs``, ``0 runs`` (``nouns``: an irregular plural)."""
    return f"{n} {noun if n == 1 else (nouns or noun + 's')}"


def fmt(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        if not math.isfinite(v):
            return str(v)
        return f"{v:.4g}"
    return str(v)


def table(rows: dict, title: str = "") -> str:
    width = max((len(k) for k in rows), default=0)
    lines = [title] if title else []
    lines += [f"  {k:<{width}}  {fmt(v)}" for k, v in rows.items()]
    return "\n".join(lines)


def _clean(obj):
    """JSON has no inf/nan: write them as null (the figure is then explained in notes)."""
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    return obj


def write_json(path: str, obj: dict) -> None:
    text = json.dumps(_clean(obj), indent=2, allow_nan=False)   # all of it, or no file
    from hil.outcome.outputs import replacing
    with replacing(path) as f:
        f.write(text + "\n")


def write_csv(path: str, series: dict) -> None:
    from hil.outcome.outputs import replacing
    cols = list(series)
    with replacing(path) as f:
        w = csv.writer(f)
        w.writerow(cols)
        for row in zip(*(series[c] for c in cols)):
            w.writerow([repr(float(x)) for x in row])


# exit statuses (hil.outcome.verdict's, repeated: this module imports nothing of the app)
_HELD, _NOT_HELD, _READER_GONE = 0, 1, 141


def deliver(lines: Iterable[str], writers: Iterable[tuple[str, str, Callable[[], object]]],
            status: int) -> int:
    """End a command: print ``lines`` (the verdict first), then run each output writer
    ``(option, path, write)``.  Printed first, the verdict is seen whatever a writer does;
    the paths were checked before any work (hil/outcome/outputs.py), so a writer that fails
    now (a full disk, a figure that cannot be drawn) costs one line on stderr naming the
    option, the path and why, and the other files are still written; the exit status is
    then 1 where it was 0 (what was asked for is not all there).  A reader that went away
    (``| head``) stops the printing, not the writing: 141 once the files are written."""
    gone = False
    try:
        text = "\n".join(lines)
        if text:
            print(text)
        sys.stdout.flush()
    except BrokenPipeError:
        gone = True
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    failed = 0
    for option, path, write in writers:
        try:
            write()
        except Exception as err:  # noqa: BLE001 - the boundary: one line, never a traceback
            failed += 1
            first = str(err).strip().splitlines()[0] if str(err).strip() else ""
            print(f"sma-hil: {option} {path}: not written: {type(err).__name__}"
                  + (f": {first}" if first else ""), file=sys.stderr, flush=True)
    if gone:
        return _READER_GONE
    return _NOT_HELD if failed and status == _HELD else status
