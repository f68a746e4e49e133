"""One place that decides whether the physics' inner loops are compiled: the same switch
as the firmware's (firmware_model/jit.py; hil may import firmware_model, never the
reverse).

The plant runs many sub-steps per controller tick; in plain Python each
Krasnoselskii-Pokrovskii update costs 7-14 us of numpy call overhead (`sma-hil bench-plant`
prints that baseline beside the compiled step: 11.3 us for both wires at K = 20),
which caps the virtual rig near real time.  numba compiles the same loops to machine
code.  ``NUMBA_DISABLE_JIT=1`` (numba's own switch) runs them as plain Python, which is
slow but gives identical results; it is how the tests check the kernels are ordinary
Python.
"""
from __future__ import annotations

from firmware_model.jit import njit, overload, py

__all__ = ["njit", "overload", "py"]
