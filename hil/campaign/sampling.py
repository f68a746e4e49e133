"""Which values sample ``index`` gets: a function of (seed, index) and the spec, nothing else.

Layout: the grid points are numbered in row-major order over the ``[grid]`` keys as
written (the last key varies fastest); each point gets ``draws`` rows (``samples``, or 1
for a grid alone).  Sample ``index`` is grid point ``index // draws``, draw
``index % draws``.

Draw ``d`` of a varied key comes from its own generator,
``numpy.random.default_rng([seed, d, key_id(key)])`` (a SeedSequence over the three
numbers), so:

- a sample's values need no other sample (reproducible alone, independent of batching);
- each key's draws do not depend on the other keys: adding a key to [vary] or
  reordering the file leaves the existing keys' draws as they were;
- every grid point sees the same random draws (common random numbers): differences
  between grid points are the grid's effect, not the luck of different draws.

Values are computed by the client (never on the workers), so the numpy version of the
workers cannot change them; they reach the bench as ``--set KEY=repr(value)`` text, the
same text the reproducing command carries, so the command runs the very same bench.
"""
from __future__ import annotations

import hashlib
import math
import shlex

import numpy as np

from hil.campaign.spec import Dist, Spec, toml_value


def key_id(key: str) -> int:
    """64 bits of SHA-256 of the key: a stable stream number (Python's hash() is salted)."""
    return int.from_bytes(hashlib.sha256(key.encode()).digest()[:8], "little")


def draw(dist: Dist, seed: int, d: int):
    rng = np.random.default_rng([seed, d, key_id(dist.key)])
    if dist.kind == "normal":
        return float(rng.normal(dist.p("mean"), dist.p("sd")))
    if dist.kind == "uniform":
        return float(rng.uniform(dist.p("low"), dist.p("high")))
    if dist.kind == "lognormal":
        return float(dist.p("median") * math.exp(dist.p("sigma") * rng.standard_normal()))
    vals, w = dist.p("values"), dist.p("weights")
    p = None if w is None else np.asarray(w, dtype=float) / sum(w)
    return vals[int(rng.choice(len(vals), p=p))]


def position(spec: Spec, index: int) -> tuple[int, int]:
    """(grid point, draw) of a sample."""
    if not 0 <= index < spec.rows:
        raise IndexError(f"sample {index} outside 0..{spec.rows - 1}")
    return divmod(index, spec.draws)


def grid_values(spec: Spec, point: int) -> dict:
    out = {}
    for key, vals in reversed(spec.grid):           # the last key varies fastest
        point, i = divmod(point, len(vals))
        out[key] = vals[i]
    return {k: out[k] for k, _ in spec.grid}


def values(spec: Spec, index: int) -> dict:
    """Every parameter of sample ``index``, grid keys first (the Parquet column order)."""
    g, d = position(spec, index)
    out = grid_values(spec, g)
    if spec.samples > 0:
        out.update({dist.key: draw(dist, spec.seed, d) for dist in spec.vary})
    return out


def overrides(spec: Spec, vals: dict) -> list[str]:
    """What the bench is loaded with: the spec's fixed overrides, then the sample's."""
    return list(spec.sets) + [f"{k}={toml_value(v)}" for k, v in vals.items()]


def command(spec: Spec, vals: dict) -> str:
    """The shell command that runs this sample alone (``sma-hil sim``, same verdict)."""
    args = ["sma-hil", "sim", spec.bench]
    for o in overrides(spec, vals):
        args += ["--set", o]
    return shlex.join(args)


def all_values(spec: Spec, indices) -> list[dict]:
    """``values`` for many samples, each draw computed once for all grid points."""
    cache: dict[int, dict] = {}
    out = []
    for i in indices:
        g, d = position(spec, i)
        if d not in cache:
            cache[d] = ({dist.key: draw(dist, spec.seed, d) for dist in spec.vary}
                        if spec.samples > 0 else {})
        out.append({**grid_values(spec, g), **cache[d]})
    return out
