"""The Parquet file: one row per sample, sorted by index, with a fixed schema.

Columns, in order: ``index``, ``seed`` (the campaign's), ``grid_point``, ``draw``; one
column per grid and varied key, named by the key; ``status`` (ok / invalid / error),
``error``, ``held``, ``reason`` (the verdict's first reason), ``failed_check``; every
figure of ``hil.measure.metrics.SCALARS`` (null where it does not apply or the sample did not
run), ``supervisor_first_fault`` (by name); the timing columns of
``engine.TIMING_COLUMNS``.  The schema's metadata carries the spec's text, the bench and
the sma-hil and numpy versions, so a file says what produced it.
"""
from __future__ import annotations

import json

from hil.measure.metrics import SCALARS

from hil.campaign.engine import TIMING_COLUMNS, sma_hil_version


def _key_type(pa, spec, key: str):
    vals = dict(spec.grid).get(key)
    if vals is None:
        d = next(d for d in spec.vary if d.key == key)
        if d.kind != "choice":
            return pa.float64()
        vals = d.p("values")
    if all(isinstance(v, bool) for v in vals):
        return pa.bool_()
    if all(isinstance(v, str) for v in vals):
        return pa.string()
    if all(isinstance(v, int) for v in vals):
        return pa.int64()
    return pa.float64()


def schema(spec):
    import pyarrow as pa
    cols = [("index", pa.int64()), ("seed", pa.int64()), ("grid_point", pa.int64()),
            ("draw", pa.int64())]
    cols += [(k, _key_type(pa, spec, k)) for k in spec.keys]
    cols += [("status", pa.string()), ("error", pa.string()), ("held", pa.bool_()),
             ("reason", pa.string()), ("failed_check", pa.string())]
    cols += [(k, pa.float64()) for k in SCALARS]
    cols += [("supervisor_first_fault", pa.string())]
    cols += [(k, pa.float64()) for k in TIMING_COLUMNS]
    import numpy
    meta = {"sma-hil.campaign": json.dumps({"spec": spec.path, "bench": spec.bench,
                                            "seed": spec.seed, "rows": spec.rows,
                                            "sma-hil": sma_hil_version(),
                                            "numpy": numpy.__version__}),   # it drew the values
            "sma-hil.campaign.spec_text": spec.text}
    return pa.schema(cols, metadata=meta)


def write(path: str, spec, rows: list[dict]) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq
    sch = schema(spec)
    data = {f.name: [r.get(f.name) for r in rows] for f in sch}
    for k in spec.keys:        # a choice mixing ints and floats is a float column
        if pa.types.is_floating(sch.field(k).type):
            data[k] = [None if v is None else float(v) for v in data[k]]
    from hil.outcome.outputs import replacing
    with replacing(path, binary=True) as f:
        pq.write_table(pa.Table.from_pydict(data, schema=sch), f)


def read(path: str) -> dict:
    """The columns as Python lists (for the summary of a file, and for tests)."""
    import pyarrow.parquet as pq
    return pq.read_table(path).to_pydict()


def columns(spec, rows: list[dict]) -> dict:
    """The rows in memory as the same columns ``read`` returns."""
    return {f.name: [r.get(f.name) for r in rows] for f in schema(spec)}
