"""One source, two forms: the firmware, the plant and the offline loop compiled (numba)
and the same functions run as Python (``NUMBA_DISABLE_JIT=1``) give the same results.

tests/helpers/forms.py runs every preset through the offline loop, the firmware, the
supervisor, the encoder and the KP operator on random inputs, and writes all outputs;
it runs here twice, in subprocesses with and without the compiler.  Equality is exact:
numba compiles without fastmath, so every arithmetic operation is the same IEEE-754
operation in the same order, and math functions call the same C library; a platform
where that fails is worth knowing about, not a tolerance to widen."""
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


def _run(tmp_path, disable_jit: str) -> dict:
    out = tmp_path / f"forms_{disable_jit}.npz"
    env = dict(os.environ, NUMBA_DISABLE_JIT=disable_jit)
    r = subprocess.run([sys.executable, "-m", "tests.helpers.forms", str(out)], cwd=ROOT,
                       env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    with np.load(out) as z:
        return {k: z[k] for k in z.files}


@pytest.mark.slow
def test_compiled_and_python_forms_agree_exactly(tmp_path):
    compiled, python = _run(tmp_path, "0"), _run(tmp_path, "1")
    assert compiled.keys() == python.keys()
    differ = [k for k in compiled if not np.array_equal(compiled[k], python[k], equal_nan=True)]
    assert not differ, f"the two forms differ in {differ}"
    # not vacuous: the presets moved and heated, the firmware ran, faulted and recovered
    sim = [k.split("/")[1] for k in compiled if k.startswith("sim/") and k.endswith("/t_s")]
    assert len(sim) >= 10
    for name in sim:
        if compiled[f"sim/{name}/duty_pos"].max() > 0.0:
            assert np.ptp(compiled[f"sim/{name}/theta_rad"]) > 1e-5, name    # the flap turned
    fw = compiled["firmware/random"]
    states, faults = set(fw[:, 2]), set(fw[:, 3])
    assert {3.0, 4.0} <= states and (fw[:, 0] > 0).any() and len(faults) >= 5
    assert {9.0, 10.0} <= set(compiled["supervisor/random"][:, 3])   # interlock, invalid


def test_the_built_in_law_and_plant_run_compiled_any_other_in_python():
    from hil.bench import config
    from hil.bench import assembly
    paper = assembly.simulate(config.load(ROOT / "bench_configs" / "paper_setpoint.toml"), 0.01)
    other = assembly.simulate(config.load(ROOT / "examples" / "example_law" / "example_pd.toml"),
                             0.01)
    assert paper.metrics["compiled_loop"] is True
    assert other.metrics["compiled_loop"] is False
