"""Fixed-layout state: each firmware part keeps its constants and its state in numpy
arrays (a C struct), at indices named by module constants, so its step is a plain
function over arrays that numba compiles (firmware_model/jit.py).  The classes around
those arrays give the fields back as attributes (``law.z``, ``sup.state``), the public
API the nodes and tests use; assigning one writes the array (tests set up states so).
"""
from __future__ import annotations

import numpy as np


def array(n: int, dtype=np.float64) -> np.ndarray:
    """A zeroed state array (C-contiguous, the layout compiled code is specialised on)."""
    return np.zeros(n, dtype=dtype)


def _field(arr: str, i: int, get, put, doc: str) -> property:
    def fget(self):
        return get(getattr(self, arr)[i])

    def fset(self, value):
        getattr(self, arr)[i] = put(value)
    return property(fget, fset, doc=doc)


def real(arr: str, i: int, doc: str = "") -> property:
    """Attribute ``float(self.<arr>[i])``."""
    return _field(arr, i, float, float, doc)


def integer(arr: str, i: int, doc: str = "") -> property:
    return _field(arr, i, int, int, doc)


def flag(arr: str, i: int, doc: str = "") -> property:
    return _field(arr, i, bool, bool, doc)


def member(arr: str, i: int, members: tuple, doc: str = "") -> property:
    """An IntEnum field: ``members[value]`` (values 0..n-1, as the DBC's tables are)."""
    return _field(arr, i, lambda v: members[int(v)], int, doc)
