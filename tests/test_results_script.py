"""scripts/results.py, against a fake ``sma-hil`` (no real run: the script's own logic).

A run holds only when its exit status is 0 *and* its JSON says ``verdict.held``; the page
carries the figures of the JSON it read and no other; one run that did not hold makes the
script exit 1 and the page say which."""
import importlib.util
import json
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
spec = importlib.util.spec_from_file_location("results_script", ROOT / "scripts" / "results.py")
results = importlib.util.module_from_spec(spec)
spec.loader.exec_module(results)

# a fake sma-hil: writes the JSON named by --json with the verdict and figures the test
# chose (FAKE_RC / FAKE_HELD pick one command by its first argument), prints a headline
FAKE = textwrap.dedent('''
    import json, os, sys
    args = sys.argv[1:]
    if args[0] == "benches":
        print("packaged benches (/x); use a name or a path of your own:")
        print("  bench_a   the first")
        print("  bench_b   the second")
        sys.exit(0)
    if args[0] == "path":
        print("/data/" + args[-1] + ".csv")
        sys.exit(0)
    bad = os.environ.get("FAKE_BAD", "")
    rc, held = int(os.environ.get("FAKE_RC", "0")), os.environ.get("FAKE_HELD", "1") == "1"
    if args[0] != bad:
        rc, held = 0, True
    print(("HELD: " if held else "NOT HELD: ") + "fake " + args[0])
    if "--json" in args and os.environ.get("FAKE_NO_JSON") != args[0]:
        data = {"verdict": {"held": held}, "rise_time_s": 0.0123, "max_wire_temp_K": 66.6,
                "rows": [], "figures": {}}
        open(args[args.index("--json") + 1], "w").write(json.dumps(data))
    sys.exit(rc)
''')


@pytest.fixture()
def fake(tmp_path, monkeypatch):
    exe = tmp_path / "fake_sma_hil.py"
    exe.write_text(FAKE)
    monkeypatch.setattr(results, "sma_hil", lambda: [sys.executable, str(exe)])
    for var in ("FAKE_BAD", "FAKE_RC", "FAKE_HELD", "FAKE_NO_JSON"):
        monkeypatch.delenv(var, raising=False)
    return monkeypatch


FAST = ["--latency-seconds", "1", "--campaign-samples", "2", "--no-processes"]


@pytest.mark.parametrize("rc, held, no_json, expect", [
    (0, True, False, True),
    (0, False, False, False),       # exit 0 but the verdict says not held: not held
    (1, True, False, False),        # the verdict says held but the exit status does not
    (1, False, False, False),
    (0, True, True, False),         # no JSON: nothing to read, not held
])
def test_a_run_holds_only_on_exit_0_and_its_verdict(fake, tmp_path, rc, held, no_json, expect):
    fake.setenv("FAKE_BAD", "sim")
    fake.setenv("FAKE_RC", str(rc))
    fake.setenv("FAKE_HELD", "1" if held else "0")
    if no_json:
        fake.setenv("FAKE_NO_JSON", "sim")
    run = results.Run("sim:x", ["sim", "x", "--json", "s.json"], "s.json")
    run.run(results.sma_hil(), tmp_path)
    assert run.held is expect, run.why


def test_every_run_held_writes_the_page_from_the_json_and_exits_0(fake, tmp_path, capsys):
    out = tmp_path / "results.md"
    assert results.main(["--output", str(out), *FAST]) == 0
    first = capsys.readouterr().out.splitlines()[0]
    assert first.startswith("HELD: every run held")
    page = out.read_text()
    assert "Every run held" in page and "NOT HELD" not in page
    assert "`sma-hil sim bench_a --json sim-bench_a.json`" in page      # every packaged bench
    assert "`sma-hil sim bench_b --json sim-bench_b.json`" in page
    assert "| `bench_a` | 12.3 |" in page          # rise_time_s 0.0123 s, read, in ms
    assert "66.6" in page
    assert "load average at start" in page and "Python" in page


def test_one_run_that_did_not_hold_is_named_and_the_exit_is_1(fake, tmp_path, capsys):
    fake.setenv("FAKE_BAD", "latency")
    fake.setenv("FAKE_RC", "1")
    fake.setenv("FAKE_HELD", "0")
    out = tmp_path / "results.md"
    assert results.main(["--output", str(out), *FAST]) == 1
    first = capsys.readouterr().out.splitlines()[0]
    assert first.startswith("NOT HELD: 1 of") and "sma-hil latency" in first
    page = out.read_text()
    assert "**NOT HELD: 1 of" in page and "`sma-hil latency --seconds 1 --json latency.json`" in page


def test_a_bad_output_directory_is_exit_2_before_any_run(fake, tmp_path):
    with pytest.raises(SystemExit) as e:
        results.main(["--output", str(tmp_path / "no" / "such" / "r.md")])
    assert e.value.code == 2


def test_numbers_keep_their_digits():
    assert [results.num(x) for x in (0.0477, 773.2, 13.68, 42426.1, 5.68e-300, None, 0, 20)] == \
        ["0.0477", "773", "13.7", "42426", "5.68e-300", "–", "0", "20"]
