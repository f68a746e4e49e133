"""Identification of a wire from measured records (docs/identify.md).

    kp.py       KP weights theta_ij >= 0 and the linear term m from temperature/output
                loops: the operator's own discrete rule run over the data's temperatures
                gives a regressor matrix, linear in the weights; non-negative least
                squares with Tikhonov smoothing solves it.
    thermal.py  a and b of eq. (3) from a heating/cooling record: exact zero-order-hold
                discretisation, nonlinear least squares, standard errors.
    data.py     CSV loading and the checks both share (columns, NaNs, time, size).

The commands ``sma-hil identify`` and ``sma-hil identify-thermal`` are
``hil.app.commands.identify``.
"""

DEFAULT_SMOOTH = 1e-6   # Tikhonov lambda of kp.fit; why: docs/identify.md "Regularisation"
