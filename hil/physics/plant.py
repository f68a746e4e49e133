"""The rig's physics: pulley and flap, eq. (2), driven by two antagonistic SMA wires.

Sign convention (documented in docs/model.md): theta > 0 is the direction the
*positive* wire pulls.  Each wire i has its own temperature above ambient T_i
(eq. 3: dT/dt = -a T + b P_i, P_i >= 0 only heats) and its own KP state h_i in
[-1, 1] (cold martensite -1, hot austenite +1).  The pulley feels

    J th'' + rho th' + k_s r^2 th = r (k_c/2)(h_pos - h_neg) - r f_d - r f_a

where f_d is the cold (stretched) wire's deformation resistance, bounded by F_d and
proportional to its martensite fraction and stretch, and f_a the aerodynamic force
(M_a = r f_a).  With one wire cold (h = -1) this is eq. (2) up to the affine shift
(h+1)/2, which keeps theta = 0 the both-cold equilibrium of the paper's prestrain.

Integration, fixed step dt: the temperature is advanced exactly (power is a
zero-order hold), the KP memory committed once per step at the new temperature, and
the linear mechanics advanced by its exact zero-order-hold discretisation with the
wire, resistance and disturbance torque held over the step.  So a linear response
(constant torque) is exact to rounding, and the only splitting error is the torque
hold, O(dt).

The KP memory is committed by :func:`~hil.physics.hysteresis.kp_commit` (O(K) per
step, the output summed incrementally); ``full_kp = True`` commits with the reference
update over every kernel and sums the output in full instead (``sma-hil bench-plant``
times both; the tests hold them equal).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hil.physics.hysteresis import (ACC, AUX_SIZE, KPHysteresis, kp_commit, kp_output,
                                    kp_reset, kp_update_full)
from hil.physics.jit import njit

# state vector layout
TH, OM, T_POS, T_NEG, H_POS, H_NEG = range(6)
# params vector layout (the last three: the KP grid's 2/a_K, its m, its K)
(AD00, AD01, AD10, AD11, BD0, BD1, E_A, G_T, R, HALF_KC, F_D, STROKE, TWO_OVER_A, M_LIN,
 LEVELS, PRM_SIZE) = range(16)


@dataclass(frozen=True)
class PlantParams:
    pulley_radius_m: float
    inertia_kg_m2: float
    viscous_friction_Nms_per_rad: float
    stiffness_N_per_m: float          # k_s: wires' elastic stiffness referred to the pulley rim
    contraction_force_N: float        # k_c: force per unit of h
    cold_resistance_force_N: float    # F_d: bound of the cold wire's resistance
    stroke_rad: float                 # angle at which the cold wire reaches full stretch
    cooling_rate_per_s: float         # a
    heating_gain_K_per_J: float       # b

    @property
    def alpha(self) -> float:
        return self.viscous_friction_Nms_per_rad / self.inertia_kg_m2

    @property
    def beta(self) -> float:
        return self.stiffness_N_per_m * self.pulley_radius_m ** 2 / self.inertia_kg_m2

    @property
    def eta(self) -> float:
        return self.pulley_radius_m / self.inertia_kg_m2

    @property
    def b1(self) -> float:
        """Gain from one wire's hysteresis output h to the angular acceleration: the
        torque law above applies k_c/2 per unit of h of either wire, so d(th'')/dh =
        k_c r / (2 J).  (The paper's b1 = k_c r / J is for its h in [0, 1]; here h spans
        [-1, 1], twice the range for the same force.)"""
        return 0.5 * self.contraction_force_N * self.pulley_radius_m / self.inertia_kg_m2


def expm(a: np.ndarray) -> np.ndarray:
    """Matrix exponential by scaling and squaring a Taylor series (small matrices)."""
    norm = np.abs(a).sum(axis=1).max()
    s = max(0, int(math.ceil(math.log2(norm))) + 1) if norm > 0.5 else 0
    x = a / 2.0 ** s
    out, term = np.eye(len(a)), np.eye(len(a))
    for k in range(1, 25):
        term = term @ x / k
        out = out + term
    for _ in range(s):
        out = out @ out
    return out


def zoh_mechanics(p: PlantParams, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact discretisation of x' = A x + B tau, x = (theta, omega), tau held over dt."""
    aug = np.zeros((3, 3))
    aug[0, 1] = 1.0
    aug[1, 0], aug[1, 1] = -p.beta, -p.alpha
    aug[1, 2] = 1.0 / p.inertia_kg_m2
    e = expm(aug * dt)
    return e[:2, :2], e[:2, 2]


@njit
def _commit(k, aux, s_lo, s_hi, weights, prm, t_new, t_old, full):
    """Commit one wire's temperature; its KP output h."""
    if full:
        kp_update_full(k, s_lo, s_hi, prm[TWO_OVER_A], t_new, t_old)
        return kp_output(k, weights, prm[M_LIN], t_new)
    kp_commit(k, aux, s_lo, s_hi, weights, prm[TWO_OVER_A], int(prm[LEVELS]), t_new, t_old)
    return aux[ACC] + prm[M_LIN] * t_new


@njit
def advance(state, kernels, aux, s_lo, s_hi, weights, prm, p_pos, p_neg, f_a, n_sub, full):
    """n_sub fixed steps with wire powers p_pos, p_neg [W] and aerodynamic force f_a [N]."""
    e_a, g_t = prm[E_A], prm[G_T]
    r, half_kc, f_dmax, stroke = prm[R], prm[HALF_KC], prm[F_D], prm[STROKE]
    th, om = state[TH], state[OM]
    t_pos, t_neg = state[T_POS], state[T_NEG]
    k_pos, k_neg, a_pos, a_neg = kernels[0], kernels[1], aux[0], aux[1]
    h_pos, h_neg = state[H_POS], state[H_NEG]
    for _ in range(n_sub):
        t_new = t_pos * e_a + g_t * p_pos
        h_pos = _commit(k_pos, a_pos, s_lo, s_hi, weights, prm, t_new, t_pos, full)
        t_pos = t_new
        t_new = t_neg * e_a + g_t * p_neg
        h_neg = _commit(k_neg, a_neg, s_lo, s_hi, weights, prm, t_new, t_neg, full)
        t_neg = t_new
        # cold-wire resistance: the wire being stretched resists in proportion to its
        # martensite fraction and its stretch, never more than F_d
        if th >= 0.0:
            cold = min(max((1.0 - h_neg) * 0.5, 0.0), 1.0)
            f_d = f_dmax * cold * min(th / stroke, 1.0)
        else:
            cold = min(max((1.0 - h_pos) * 0.5, 0.0), 1.0)
            f_d = -f_dmax * cold * min(-th / stroke, 1.0)
        tau = r * (half_kc * (h_pos - h_neg) - f_d - f_a)
        th, om = (prm[AD00] * th + prm[AD01] * om + prm[BD0] * tau,
                  prm[AD10] * th + prm[AD11] * om + prm[BD1] * tau)
    state[TH], state[OM] = th, om
    state[T_POS], state[T_NEG] = t_pos, t_neg
    state[H_POS], state[H_NEG] = h_pos, h_neg


class Plant:
    """Both wires and the flap, stepped at a fixed ``dt_s``."""

    def __init__(self, params: PlantParams, hysteresis: KPHysteresis, dt_s: float):
        if not dt_s > 0:
            raise ValueError(f"plant dt_s must be > 0, got {dt_s}")
        self.params, self.dt_s = params, float(dt_s)
        self.hyst = hysteresis
        ad, bd = zoh_mechanics(params, self.dt_s)
        a = params.cooling_rate_per_s
        e_a = math.exp(-a * self.dt_s)
        h = hysteresis
        self.prm = np.array([ad[0, 0], ad[0, 1], ad[1, 0], ad[1, 1], bd[0], bd[1], e_a,
                             params.heating_gain_K_per_J * (1.0 - e_a) / a,
                             params.pulley_radius_m, params.contraction_force_N / 2,
                             params.cold_resistance_force_N, params.stroke_rad,
                             h.two_over_a, h.m, h.levels])
        self.state = np.zeros(6)
        self.kernels = np.empty((2, len(h.weights)))
        self.aux = np.zeros((2, AUX_SIZE))
        self.full_kp = False
        self.reset()

    def reset(self) -> None:
        """The paper's t = 0: both wires cold at ambient, prestrained, flap at rest at 0."""
        self.state[:] = 0.0
        kp_reset(self.kernels, self.aux, self.hyst.weights)
        self.state[H_POS] = self.state[H_NEG] = -1.0
        self.time_s = 0.0

    def arrays(self) -> tuple:
        """What :func:`advance` works on (state, memory, grid, parameters), for a compiled
        caller that runs the plant without this object."""
        h = self.hyst
        return (self.state, self.kernels, self.aux, h.s_lo, h.s_hi, h.weights, self.prm)

    def advance(self, p_pos_W: float, p_neg_W: float, f_a_N: float, n_steps: int) -> None:
        if p_pos_W < 0 or p_neg_W < 0:
            raise ValueError(f"wire power only heats: got {p_pos_W} W, {p_neg_W} W")
        h = self.hyst
        advance(self.state, self.kernels, self.aux, h.s_lo, h.s_hi, h.weights, self.prm,
                float(p_pos_W), float(p_neg_W), float(f_a_N), int(n_steps), bool(self.full_kp))
        self.time_s += n_steps * self.dt_s

    @property
    def theta_rad(self) -> float:
        return float(self.state[TH])

    @property
    def omega_rad_s(self) -> float:
        return float(self.state[OM])

    @property
    def temps_K(self) -> tuple[float, float]:
        return float(self.state[T_POS]), float(self.state[T_NEG])

    @property
    def h(self) -> tuple[float, float]:
        return float(self.state[H_POS]), float(self.state[H_NEG])
