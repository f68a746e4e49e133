"""Many campaign specs on one Dask cluster: what scripts/tune_family.py and
scripts/claims_map.py run their simulations with (the campaign engine of
``sma-hil campaign``, docs/campaign.md).

Each spec is written to a file first, so any of them can be run alone with
``sma-hil campaign SPEC.toml``; its rows are written next to it as the campaign's own
Parquet (``SPEC.parquet``) and returned.  One LocalCluster serves them all (starting one
per spec would cost seconds each).
"""
from __future__ import annotations

import json
import logging
import os
from pathlib import Path


def toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    return repr(v)


def spec_text(*, bench: str, seed: int, samples: int, sets=(), vary=None, grid=None,
              description: str = "") -> str:
    """A campaign spec: ``vary`` {key: {dist: ..., params}}, ``grid`` {key: [values]}."""
    lines = [f"description = {toml_value(description)}", f"bench = {toml_value(bench)}",
             f"samples = {samples}", f"seed = {seed}", f"set = {toml_value(list(sets))}"]
    for key, d in (vary or {}).items():
        lines.append(f'\n[vary."{key}"]')
        lines += [f"{k} = {toml_value(v)}" for k, v in d.items()]
    if grid:
        lines.append("\n[grid]")
        lines += [f'"{k}" = {toml_value(list(v))}' for k, v in grid.items()]
    return "\n".join(lines) + "\n"


class Cluster:
    """A LocalCluster of ``workers`` processes, one thread each (the loop holds the GIL)."""

    def __init__(self, workers: int | None = None):
        from distributed import Client, LocalCluster
        n = workers or len(os.sched_getaffinity(0))
        self.cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                    host="127.0.0.1", dashboard_address="127.0.0.1:0",
                                    silence_logs=logging.ERROR)
        self.client = Client(self.cluster)
        self.workers = n

    def run(self, path: str | Path) -> list[dict]:
        """The spec at ``path``, every sample; its Parquet beside it; the rows."""
        from hil.campaign import engine, results, spec
        s = spec.load(str(path))
        out = engine.execute(s, self.client, self.workers)
        if out.signal is not None:
            raise KeyboardInterrupt
        results.write(str(Path(path).with_suffix(".parquet")), s, out.rows)
        return out.rows

    def close(self) -> None:
        self.client.close()
        self.cluster.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
