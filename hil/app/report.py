"""Plain-text tables for the terminal and the files a run writes (JSON, CSV)."""
from __future__ import annotations

import csv
import json
import math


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
    from hil.app.outputs import replacing
    with replacing(path) as f:
        json.dump(_clean(obj), f, indent=2, allow_nan=False)
        f.write("\n")


def write_csv(path: str, series: dict) -> None:
    from hil.app.outputs import replacing
    cols = list(series)
    with replacing(path) as f:
        w = csv.writer(f)
        w.writerow(cols)
        for row in zip(*(series[c] for c in cols)):
            w.writerow([repr(float(x)) for x in row])
