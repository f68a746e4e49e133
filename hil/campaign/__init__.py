"""``sma-hil campaign``: Monte-Carlo draws and full-factorial sweeps over any bench key.

A spec file (``spec.py``, format in docs/campaign.md) names a bench, a sample count, a
seed, the distributions of the varied keys (``[vary]``) and an optional grid
(``[grid]``).  Each sample is one offline simulation of the bench with its values
applied as ``--set`` overrides; its values depend only on (seed, sample index)
(``sampling.py``), so any sample is reproduced alone by ``sma-hil sim BENCH --set ...``.
Samples run in batches on Dask distributed (``engine.py``: a LocalCluster by default,
or ``--scheduler``); one Parquet row per sample, a summary (pass rate, worst samples,
Spearman sensitivities: ``summary.py``) as JSON and as a table, plots (``plots.py``).

``spec`` imports no numpy, dask or pyarrow; ``sampling`` and ``summary`` import numpy,
and ``engine``, ``results`` and ``plots`` import dask, pyarrow and matplotlib inside their
functions.  The command is ``hil.app.commands.campaign`` (it imports them inside ``run``:
the parser is built for every ``sma-hil`` call).
"""
from __future__ import annotations

#: modules checked before any work, with the requirement (pyproject's ``campaign``
#: extra) that provides each
MODULES = {"distributed": "dask[distributed]", "dask": "dask[distributed]",
           "pyarrow": "pyarrow", "tqdm": "tqdm"}
