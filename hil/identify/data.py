"""Reading a measured record and the checks every identification shares.

A record is a comma-separated file with one header row naming the columns; lines that
are empty or start with '#' are skipped, so a file can carry its provenance in
comments.  Only the columns asked for must be numeric (a file may also hold text, such
as time stamps, in other columns).  Every problem is a ``ConfigError(path, key,
problem)``: the CLI prints it as one line and exits 2.  ``key`` names the option the
user can change (``--temp-col``) or ``data`` when the file itself is at fault.
"""
from __future__ import annotations

import csv
import math
import os
import stat
from pathlib import Path

import numpy as np

from drivers.errors import ConfigError

TEMP_UNITS = ("C", "K-above-ambient")


def read_columns(path: str | Path, wanted: dict[str, str]) -> dict[str, np.ndarray]:
    """``wanted`` maps an option name (``--temp-col``) to a column name; returns the
    option name mapped to that column as floats."""
    p = str(path)
    try:
        # a regular file only: a FIFO would block the reading, a device never end it
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            os.close(fd)
            raise ConfigError(p, "data", "is not a regular file")
        os.set_blocking(fd, True)
        with open(fd, newline="") as f:
            lines = [ln for ln in f if ln.strip() and not ln.lstrip().startswith("#")]
    except FileNotFoundError as err:
        raise ConfigError(p, "data", "no such file") from err
    except (OSError, UnicodeDecodeError) as err:
        raise ConfigError(p, "data", f"cannot read: {err}") from err
    if not lines:
        raise ConfigError(p, "data", "the file is empty; a header row naming the columns "
                                     "and the measured rows are needed")
    rows = list(csv.reader(lines))
    header = [h.strip() for h in rows[0]]
    for opt, name in wanted.items():
        if name not in header:
            raise ConfigError(p, opt, f"no column {name!r}; columns found: {', '.join(header)}")
    idx = {opt: header.index(name) for opt, name in wanted.items()}
    out = {opt: np.empty(len(rows) - 1) for opt in wanted}
    for r, row in enumerate(rows[1:]):
        line_no = r + 1  # data rows counted from 1 after the header, '#' lines not counted
        for opt, i in idx.items():
            cell = row[i].strip() if i < len(row) else ""
            try:
                v = float(cell)
            except ValueError:
                raise ConfigError(p, opt, f"data row {line_no} after the header, column "
                                          f"{wanted[opt]!r}: {cell!r} is not a number") from None
            if not math.isfinite(v):
                raise ConfigError(p, opt, f"data row {line_no} after the header, column {wanted[opt]!r}: "
                                          f"{cell or 'empty'} (NaN or infinite); every value "
                                          "must be a finite number: drop or fill such rows")
            out[opt][r] = v
    return out


def check_points(path, n: int, minimum: int, why: str) -> None:
    if n < minimum:
        raise ConfigError(str(path), "data", f"{n} data rows; at least {minimum} are needed ({why})")


def check_time(path, t: np.ndarray, opt: str = "--time-col") -> None:
    """Time must increase strictly: a repeated or backward stamp is a logging fault
    (or concatenated records), and the thermal model needs every step > 0."""
    d = np.diff(t)
    bad = np.flatnonzero(~(d > 0))
    if bad.size:
        k = int(bad[0])
        raise ConfigError(str(path), opt, f"time must increase strictly; data rows {k + 1} "
                                          f"({t[k]:g}) and {k + 2} ({t[k + 1]:g}) after the "
                                          "header do not")


def check_varies(path, x: np.ndarray, opt: str, what: str) -> None:
    if not np.ptp(x) > 0:
        raise ConfigError(str(path), opt, f"{what} is constant ({x[0]:g}) over the record; "
                                          "nothing can be identified from it")


def temperature_above_ambient(path, temp: np.ndarray, unit: str | None,
                              ambient_C: float | None) -> np.ndarray:
    """The model's temperature is K above ambient: T_model = T_C - ambient_C for degC
    data (a difference of degrees Celsius is a difference of kelvin)."""
    p = str(path)
    if unit not in TEMP_UNITS:
        raise ConfigError(p, "--temp-unit", f"say which unit the temperature column is in: "
                                            f"{' or '.join(TEMP_UNITS)}")
    if unit == "C":
        if ambient_C is None or not math.isfinite(ambient_C):
            raise ConfigError(p, "--ambient-C", "needed with --temp-unit C: the model's "
                                                "temperatures are K above ambient "
                                                "(T_model = T_C - ambient_C)")
        return temp - ambient_C
    if ambient_C is not None:
        raise ConfigError(p, "--ambient-C", "only with --temp-unit C (the data are already "
                                            "K above ambient)")
    return temp.copy()
