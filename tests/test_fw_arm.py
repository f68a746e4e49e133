"""The board image (rig_firmware/board/nucleo_f446re) cross-compiled with
arm-none-eabi-gcc -Wall -Wextra -Werror: ELF, .bin and .hex; flash <= 32 KiB and RAM
<= 8 KiB (the stack included) by arm-none-eabi-size; no double-precision helper linked
(nm), the 1 kHz path being single precision on a single-precision FPU.

Without the cross compiler these tests skip, saying so, unless SMA_HIL_REQUIRE_ARM=1
(CI sets it in .ci/run, so that CI can never skip them)."""
from __future__ import annotations

import os
import re
import shutil
import subprocess

import pytest

from tests.helpers import rig_c

FLASH_BUDGET, RAM_BUDGET = 32 * 1024, 8 * 1024
# libgcc's soft double: __aeabi_d* (arithmetic, compares, from double), __aeabi_*2d (to
# double) and the GNU names (__adddf3, __extendsfdf2, __fixdfsi, __floatsidf, ...)
DOUBLE = re.compile(r"__aeabi_d\w+|__aeabi_\w+2d\b|__\w*df\w*\d\b|__\w+sfdf\d|__\w+dfsf\d")
PREFIX = "arm-none-eabi-"


@pytest.fixture(scope="module")
def toolchain():
    if shutil.which(PREFIX + "gcc") is None:
        why = (f"{PREFIX}gcc is not installed (Debian: apt-get install gcc-arm-none-eabi "
               "libnewlib-arm-none-eabi)")
        if os.environ.get("SMA_HIL_REQUIRE_ARM") == "1":
            pytest.fail(why + "; SMA_HIL_REQUIRE_ARM=1 forbids skipping")
        pytest.skip(why)


@pytest.fixture(scope="module")
def image(toolchain, tmp_path_factory):
    build = tmp_path_factory.mktemp("rigfw-arm")
    r = subprocess.run(["make", "-C", str(rig_c.FW), f"BUILD={build}", "arm", "size"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    return build / "arm", r.stdout


def test_the_image_builds_with_warnings_as_errors(image):
    arm, log = image
    assert all((arm / f"rig_firmware.{ext}").stat().st_size > 1000 for ext in ("elf", "bin", "hex"))
    assert log.count("-Wall -Wextra -Werror") >= 9                   # every object


def test_the_image_fits_the_budget(image):
    arm, log = image
    out = subprocess.run([PREFIX + "size", str(arm / "rig_firmware.elf")], capture_output=True,
                         text=True, check=True).stdout.splitlines()
    text, data, bss = (int(x) for x in out[1].split()[:3])
    assert text + data <= FLASH_BUDGET and data + bss <= RAM_BUDGET, out
    assert f"flash {text + data} of {FLASH_BUDGET} B, RAM {data + bss} of {RAM_BUDGET} B" in log
    sections = subprocess.run([PREFIX + "size", "-A", str(arm / "rig_firmware.elf")],
                              capture_output=True, text=True, check=True).stdout
    assert re.search(r"^\.stack\s+2048\b", sections, re.M)          # counted in the RAM


def test_no_double_precision_helper_is_linked(image):
    arm, log = image
    symbols = subprocess.run([PREFIX + "nm", str(arm / "rig_firmware.elf")], capture_output=True,
                             text=True, check=True).stdout
    assert DOUBLE.findall(symbols) == []
    assert "no double-precision helper linked" in log
    assert "rig_step" in symbols and "__aeabi" not in symbols     # no soft float at all


def test_the_double_check_can_fail(toolchain, tmp_path):
    """The same flags on one line of double arithmetic: the helpers appear, and both checks
    (this module's pattern, the Makefile's) see them."""
    src = tmp_path / "d.c"
    src.write_text("volatile double g;\nint main(void) { g = g * 2.5 + (float)g; return 0; }\n"
                   "void _exit(int c) { (void)c; for (;;) {} }\n")
    elf = tmp_path / "d.elf"
    subprocess.run([PREFIX + "gcc", "-mcpu=cortex-m4", "-mthumb", "-mfloat-abi=hard",
                    "-mfpu=fpv4-sp-d16", "--specs=nano.specs", "--specs=nosys.specs", "-O1",
                    str(src), "-o", str(elf)], check=True, capture_output=True)
    symbols = subprocess.run([PREFIX + "nm", str(elf)], capture_output=True, text=True,
                             check=True).stdout
    assert "__aeabi_dmul" in DOUBLE.findall(symbols)
    make = (rig_c.FW / "Makefile").read_text()
    pattern = re.search(r"^DOUBLE_HELPERS := '(.*)'$", make, re.M).group(1).replace("$$", "$")
    grep = subprocess.run(["grep", "-E", pattern], input=symbols, capture_output=True, text=True)
    assert "__aeabi_dmul" in grep.stdout
