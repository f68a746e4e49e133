"""A campaign spec file, parsed and checked before any work.

::

    bench = "paper_setpoint"          # packaged name, or a path (relative: to this file)
    samples = 10000                   # random draws (per grid point, with a [grid])
    seed = 1                          # the draws are a function of (seed, sample index)
    set = ["scenario.duration_s=0.2"] # optional: applied to every sample, like --set
    description = "..."               # optional

    [vary."thermal.cooling_rate_per_s"]
    dist = "normal"                   # normal: mean, sd | uniform: low, high |
    mean = 15.0                       # lognormal: median, sigma (of ln x) |
    sd = 1.5                          # choice: values [, weights]

    [grid]                            # optional full factorial sweep
    "hysteresis.heat_center_K" = [60.0, 65.0, 73.0]

    [acceptance]                      # optional: bounds merged into the bench's own
    overshoot_pct_max = 40.0

Every mistake is a ConfigError naming the spec file, the key and what is allowed (the
CLI prints one line, exit status 2).  Each varied or swept key is checked against the
bench by loading the bench with one central value applied (``config.load``): a key the
bench does not have is refused here.  A distribution whose tails leave the key's range
is allowed: those samples are recorded as invalid with the bench's error, not refused.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from drivers.errors import ConfigError
from hil.bench import benches, config

TOP_KEYS = ("bench", "samples", "seed", "set", "description", "vary", "grid", "acceptance")
#: each distribution's parameters (all required; a choice's ``weights`` is optional)
DISTS = {"normal": ("mean", "sd"), "uniform": ("low", "high"),
         "lognormal": ("median", "sigma"), "choice": ("values",)}
OPTIONAL = {"choice": ("weights",)}
MAX_ROWS = 1_000_000         # rows are held in the client's memory until written
MAX_CHOICES = 10_000
SEED_MAX = 2 ** 63 - 1       # a Parquet int64 column


@dataclass(frozen=True)
class Dist:
    key: str                 # the bench key, "section.key"
    kind: str                # a key of DISTS
    params: tuple            # ((name, value), ...) in DISTS order, then optional ones

    def p(self, name: str, default=None):
        return dict(self.params).get(name, default)

    def central(self):
        """A value the bench must accept for the key to count as one of its keys."""
        if self.kind == "normal":
            return self.p("mean")
        if self.kind == "uniform":
            return 0.5 * (self.p("low") + self.p("high"))
        if self.kind == "lognormal":
            return self.p("median")
        return self.p("values")[0]


@dataclass(frozen=True)
class Spec:
    path: str
    text: str
    bench: str               # how commands and workers name the bench: packaged name or absolute path
    bench_file: str          # the bench file on this machine
    samples: int
    seed: int
    vary: tuple              # Dist, in file order
    grid: tuple              # ((key, (values...)), ...) in file order; the last key varies fastest
    sets: tuple              # applied to every sample before its values: set, --set, [acceptance]
    description: str = ""

    @property
    def keys(self) -> list[str]:
        """The parameter columns: grid keys, then varied keys."""
        return [k for k, _ in self.grid] + [d.key for d in self.vary]

    @property
    def points(self) -> int:
        return math.prod(len(v) for _, v in self.grid) if self.grid else 1

    @property
    def draws(self) -> int:
        """Rows per grid point: the samples, or one for a grid alone (samples = 0)."""
        return self.samples if self.samples > 0 else 1

    @property
    def rows(self) -> int:
        return self.points * self.draws


def _err(path, key, problem):
    return ConfigError(path, key, problem)


def _number(path, key, v, *, positive=False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise _err(path, key, f"must be a finite number, got {v!r}")
    if positive and not v > 0:
        raise _err(path, key, f"must be > 0, got {v!r}")
    return float(v)


def _integer(path, key, v, lo, hi) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
        raise _err(path, key, f"must be an integer in [{lo}, {hi}], got {v!r}")
    return v


def _kind(v) -> str | None:
    if isinstance(v, bool):
        return "bool"
    if isinstance(v, (int, float)):
        return "number" if isinstance(v, int) or math.isfinite(v) else None
    return "str" if isinstance(v, str) else None


def _values(path, key, vals, what: str) -> tuple:
    """A non-empty list of scalars of one kind (numbers may mix int and float)."""
    if not isinstance(vals, list) or not vals:
        raise _err(path, key, f"{what} must be a non-empty array, e.g. [1.0, 2.0]")
    if len(vals) > MAX_CHOICES:
        raise _err(path, key, f"{len(vals)} values: at most {MAX_CHOICES} allowed")
    kinds = {_kind(v) for v in vals}
    if None in kinds or len(kinds) > 1:
        raise _err(path, key, f"{what} must all be finite numbers, all strings or all "
                   f"booleans, got {vals!r}")
    if len(set(vals)) < len(vals):
        raise _err(path, key, f"{what} repeat a value: {vals!r}")
    return tuple(vals)


def _dist(path: str, key: str, table) -> Dist:
    where = f"vary.{key}"
    if not isinstance(table, dict):
        raise _err(path, where, 'must be a table, e.g. {dist = "normal", mean = 1.0, sd = 0.1}')
    kind = table.get("dist")
    if kind not in DISTS:
        raise _err(path, f"{where}.dist", f"{kind!r} not allowed; allowed: {', '.join(DISTS)}")
    allowed = DISTS[kind] + OPTIONAL.get(kind, ())
    for name in table:
        if name != "dist" and name not in allowed:
            raise _err(path, f"{where}.{name}", f"unknown parameter of {kind}; allowed: "
                       f"{', '.join(allowed)}")
    for name in DISTS[kind]:
        if name not in table:
            raise _err(path, f"{where}.{name}", f"missing; {kind} needs {', '.join(DISTS[kind])}")
    if kind == "choice":
        vals = _values(path, f"{where}.values", table["values"], "values")
        params = [("values", vals)]
        if "weights" in table:
            w = table["weights"]
            if not isinstance(w, list) or len(w) != len(vals):
                raise _err(path, f"{where}.weights", f"must be an array of {len(vals)} numbers "
                           "(one per value)")
            w = tuple(_number(path, f"{where}.weights", x) for x in w)
            if min(w) < 0 or not sum(w) > 0:
                raise _err(path, f"{where}.weights", f"must be >= 0 with a positive sum, got {list(w)}")
            params.append(("weights", w))
        return Dist(key, kind, tuple(params))
    a_name, b_name = DISTS[kind]
    positive_a = kind == "lognormal"          # the median of a lognormal is > 0
    a = _number(path, f"{where}.{a_name}", table[a_name], positive=positive_a)
    b = _number(path, f"{where}.{b_name}", table[b_name], positive=kind != "uniform")
    if kind == "uniform" and not a < b:
        raise _err(path, f"{where}.high", f"must exceed low ({a!r}), got {b!r}")
    return Dist(key, kind, ((a_name, a), (b_name, b)))


def _key_format(path: str, where: str, key: str) -> None:
    parts = key.split(".")
    if len(parts) != 2 or not all(parts) or parts[0] == "acceptance":
        raise _err(path, where, f"{key!r}: a bench key is written \"section.key\", quoted in "
                   "the table name (e.g. [vary.\"thermal.cooling_rate_per_s\"]); acceptance "
                   "bounds go in [acceptance]")


def _bench(path: Path, raw) -> tuple[str, str]:
    """(the name commands use, the file here): a path relative to the spec comes first."""
    text = raw.get("bench")
    if not isinstance(text, str) or not text:
        raise _err(str(path), "bench", ("missing" if text is None else f"{text!r} is not a name")
                   + '; a packaged bench name (sma-hil benches) or a bench file, e.g. '
                   'bench = "paper_setpoint"')
    local = path.parent / text
    if not Path(text).is_absolute() and local.is_file():
        f = str(local.resolve())
        return f, f
    try:
        f = benches.resolve(text)
    except ConfigError as err:
        raise _err(str(path), "bench", f"{text!r}: {err.problem}") from None
    packaged = Path(f).parent.resolve() == benches.packaged_dir().resolve()
    return (Path(f).stem if packaged else str(Path(f).resolve())), f


def toml_value(v) -> str:
    """A value as --set writes it (TOML syntax): floats by repr, which round-trips exactly."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        import json
        return json.dumps(v)          # a JSON string is a TOML basic string
    return repr(v)


def _trial(spec_path: str, bench_file: str, sets: list[str], where: str) -> None:
    try:
        config.load(bench_file, sets)
    except ConfigError as err:
        raise _err(spec_path, where, f"the bench refuses it: {err.key}: {err.problem}") from None


def load(path: str, cli_sets=(), samples: int | None = None) -> Spec:
    """The spec at ``path``; ``cli_sets`` (--set) are applied to every sample after the
    spec's own ``set``; ``samples`` (--samples) replaces the spec's count."""
    from hil.bench import toml_bounds
    p = Path(path)
    text = toml_bounds.read_text(path)          # a regular file, bounded: else ConfigError
    raw = toml_bounds.loads(text, path)
    for key in raw:
        if key not in TOP_KEYS:
            raise _err(path, key, f"unknown key; allowed: {', '.join(TOP_KEYS)}")
    bench, bench_file = _bench(p, raw)
    for key in ("samples", "seed"):
        if key not in raw:
            raise _err(path, key, "missing; a campaign states its sample count and its seed")
    n = _integer(path, "samples", raw["samples"], 0, MAX_ROWS)
    if samples is not None:
        n = _integer("--samples", str(samples), samples, 0, MAX_ROWS)
    seed = _integer(path, "seed", raw["seed"], 0, SEED_MAX)
    desc = raw.get("description", "")
    if not isinstance(desc, str):
        raise _err(path, "description", "must be a string")
    sets = raw.get("set", [])
    if not isinstance(sets, list) or not all(isinstance(s, str) for s in sets):
        raise _err(path, "set", 'must be an array of "section.key=value" strings')
    sets = list(sets) + list(cli_sets)

    acc = raw.get("acceptance", {})
    if not isinstance(acc, dict):
        raise _err(path, "acceptance", "must be a table of bounds, e.g. overshoot_pct_max = 40.0")
    for k, v in acc.items():
        _number(path, f"acceptance.{k}", v)
        sets.append(f"acceptance.{k}={toml_value(v)}")

    vary_t, grid_t = raw.get("vary", {}), raw.get("grid", {})
    for name, t in (("vary", vary_t), ("grid", grid_t)):
        if not isinstance(t, dict):
            raise _err(path, name, f'must be a table ([{name}."section.key"])')
    vary = []
    for key, table in vary_t.items():
        _key_format(path, f"vary.{key}", key)
        vary.append(_dist(path, key, table))
    grid = []
    for key, vals in grid_t.items():
        _key_format(path, f"grid.{key}", key)
        if key in vary_t:
            raise _err(path, f"grid.{key}", "is also in [vary]: a key is swept or drawn, not both")
        grid.append((key, _values(path, f"grid.{key}", vals, "grid values")))
    set_keys = {s.partition("=")[0].strip() for s in sets}
    for key in list(vary_t) + list(grid_t):
        if key in set_keys:
            raise _err(path, key, "is also set by set/--set: one fixed value or a variation, not both")

    if n == 0 and not grid:
        raise _err(path, "samples", "is 0 and there is no [grid]: nothing to run")
    if not vary and n > 1:
        raise _err(path, "samples", f"is {n} but [vary] is empty: every draw would be the same "
                   "run; samples = 0 runs a [grid] alone")
    if n == 0 and vary:
        raise _err(path, "samples", "is 0 but [vary] draws values: samples >= 1 draws per grid "
                   "point (samples = 0 means the grid alone)")
    spec = Spec(str(p), text, bench, bench_file, n, seed, tuple(vary), tuple(grid),
                tuple(sets), desc)
    if spec.rows > MAX_ROWS:
        raise _err(path, "samples", f"{spec.points} grid points x {spec.draws} draws = "
                   f"{spec.rows} rows: at most {MAX_ROWS} allowed")

    # the bench alone, with the fixed overrides, then each key with a central value
    _trial(path, bench_file, [], "bench")
    _trial(path, bench_file, sets, "set/--set/[acceptance]")
    for d in vary:
        _trial(path, bench_file, sets + [f"{d.key}={toml_value(d.central())}"], f"vary.{d.key}")
    for key, vals in grid:
        _trial(path, bench_file, sets + [f"{key}={toml_value(vals[0])}"], f"grid.{key}")
    return spec
