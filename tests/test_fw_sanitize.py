"""The kit built for the host with -fsanitize=address,undefined (make sanitize:
rig_firmware/host/rig_fuzz.c) and fed the equality test's random sequences, then random
bytes read as frames of any length and ID, steps, serial bytes and main iterations: no
sanitizer report, no crash, and the rig's invariants (rig_fuzz checks them every step)
hold.  The same build's warnings are errors (make host is part of it)."""
from __future__ import annotations

import os
import random
import shutil
import struct
import subprocess

import pytest

from tests.helpers import rig_c, rig_oracle
from tests.test_fw_core import random_case

ENV = {**os.environ, "ASAN_OPTIONS": "abort_on_error=1:detect_leaks=1",
       "UBSAN_OPTIONS": "print_stacktrace=1:halt_on_error=1"}
CONFIG_FORMAT = "<4sIIqqqIiqi5f"        # rig_fuzz.c's CFG1 header: rig_config_t's fields


@pytest.fixture(scope="module")
def fuzz(tmp_path_factory):
    if shutil.which("make") is None or shutil.which("cc") is None:
        pytest.fail("make and cc are needed to build the kit for the host")
    build = tmp_path_factory.mktemp("rigfw-host")
    subprocess.run(["make", "-s", "-C", str(rig_c.FW), f"BUILD={build}", "host", "sanitize"],
                   check=True, capture_output=True, text=True)
    return build / "asan" / "rig_fuzz"


def run(binary, data: bytes) -> str:
    r = subprocess.run([str(binary)], input=data, capture_output=True, env=ENV, timeout=60)
    assert r.returncode == 0 and not r.stderr, r.stderr.decode(errors="replace")[-3000:]
    return r.stdout.decode()


def script_bytes(values: dict, steps) -> bytes:
    """A random sequence of the equality test in rig_fuzz's format."""
    out = [struct.pack(CONFIG_FORMAT, b"CFG1", *(values[k] for k, _ in rig_c.gen().CONFIG_FIELDS))]
    prev = 1000                                     # rig_fuzz's clock starts there
    for st in steps:
        for t_us, fid, ext, data in st.frames:
            out.append(struct.pack("<BBIB8sI", 0, int(ext), fid, len(data), data.ljust(8, b"\0"),
                                   st.now_us - t_us))
        out.append(struct.pack("<BIiiiBH", 1, st.now_us - prev, st.counts, *st.temp_mK, 3,
                               st.now_us - st.judge_us if st.judge_us else 0))
        prev = st.now_us
    return b"".join(out)


def test_the_sanitizer_is_in_the_binary(fuzz):
    libs = subprocess.run(["ldd", str(fuzz)], capture_output=True, text=True).stdout
    assert "libasan" in libs and "libubsan" in libs


@pytest.fixture(scope="module")
def kit(tmp_path_factory):
    return rig_c.build(tmp_path_factory)


@pytest.mark.parametrize("seed", range(0, 24, 3))
def test_the_equality_tests_sequences_run_clean_and_end_alike(fuzz, kit, seed):
    cfg, values, steps = random_case(seed)
    summary = run(fuzz, script_bytes(values, steps)).split()
    c = rig_oracle.CRig(*kit, values)
    for st in steps:
        last = c.step(st)
    got = dict(zip(summary[::2], summary[1::2]))
    assert got["steps"] == str(len(steps)) and got["state"] == str(last.state)
    assert (got["fault"], got["first_fault"]) == (str(last.fault), str(last.first_fault))
    assert got["received"] == str(last.counts["frames_received"])
    assert got["applied"] == str(last.counts["commands_applied"])


def test_random_bytes_run_clean(fuzz):
    rng = random.Random(11)
    for n in range(12):
        data = bytes(rng.randrange(256) for _ in range(20_000 + 5_000 * n))
        summary = run(fuzz, data)
        assert summary.startswith("steps ")


def test_the_sequences_with_bytes_flipped_run_clean(fuzz):
    """Frames of the protocol's IDs with corrupted contents, lengths and times."""
    rng = random.Random(12)
    for seed in (1, 2):
        cfg, values, steps = random_case(seed)
        data = bytearray(script_bytes(values, steps))
        for i in rng.sample(range(struct.calcsize(CONFIG_FORMAT), len(data)), len(data) // 100):
            data[i] = rng.randrange(256)
        assert run(fuzz, bytes(data)).startswith("steps ")
