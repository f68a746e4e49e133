"""Configure-time design: eqs. (20), (21), (31), (35) against hand arithmetic."""
import math

import pytest

from firmware_model.design import Assumption2, check_pd, design, design_U

B = Assumption2(M1=0.25, M2=0.0, M3=0.0, N1=0.3, N2=20.0)
P = dict(b1=5e5, alpha_M=3000.0, beta=1.8e6, eta=2e4, F_d=2.0, Gamma_Nm=0.06, J=1e-6, lam=50.0,
         eps=0.05, bounds=B, mu_margin=0.1)


def test_delta_and_U_by_hand():
    Delta, mu, U, mu_lit, U_lit = design_U(**P)
    hand = (50 + 3000) * 20 + 1.8e6 * 0.3 + 0 + 0 + 2e4 * 2.0 + 0.06 / 1e-6
    assert Delta == pytest.approx(hand)
    assert mu == pytest.approx(0.1 * hand) and U == pytest.approx(2 * 1.1 * hand)
    assert mu_lit == pytest.approx(0.05 * 5e5 ** 2 * 0.55)
    assert U_lit == pytest.approx(2 * (hand + mu_lit))


def test_condition_31():
    assert check_pd(kp=10.0, kd=0.1, a=50.0, b2=400.0, K_m=0.1) == []
    v = check_pd(kp=2.0, kd=1e-3, a=50.0, b2=400.0, K_m=0.1)   # the paper's literal gains
    assert len(v) == 1 and "k_d" in v[0]
    v = check_pd(kp=1.0, kd=0.1, a=50.0, b2=400.0, K_m=0.1)
    assert len(v) == 1 and "k_p" in v[0]


def D(eps, **kw):
    args = dict(P, eps=eps, kp=10.0, kd=0.1, a=50.0, b2=400.0, K_m=0.1, K_M=0.3, xi_M=1.0)
    args.update(kw)
    return design(**args)


def test_ultimate_bound_is_finite_and_shrinks_with_the_boundary_layer():
    """Remark 1 of Theorem 1: the bound decreases with eps."""
    bounds = [D(e).ultimate_bound for e in (1.0, 0.3, 0.1, 0.03)]
    assert all(math.isfinite(b) for b in bounds)
    assert bounds == sorted(bounds, reverse=True)


def test_z_eps_solves_half_U_tanh_equal_delta():
    d = D(0.05)
    assert d.U / 2 * math.tanh(d.z_eps / 0.05) == pytest.approx(d.Delta, rel=1e-9)


def test_no_finite_bound_is_reported_as_such():
    d = D(0.05, kd=1e-9, kp=1.0)
    assert math.isinf(d.ultimate_bound)
    assert any("no finite bound" in n for n in d.notes)


@pytest.mark.parametrize("J,rho,k", [(1e-6, 2e-3, 1.54), (1e-6, 2e-4, 1.54), (1e-6, 2e-3, 0.5),
                                     (1e-6, 5e-3, 1.54), (2e-6, 2e-3, 1.0)])
def test_rate_bound_is_the_l1_norm_of_the_rate_impulse_response(J, rho, k):
    """N2 = "rig": against a numerical L1 norm (scipy's impulse response of s/(J s^2 +
    rho s + k)) and against the worst input itself, a torque switching at g's sign
    changes, integrated by scipy's lsim."""
    import numpy as np
    from scipy import signal
    from firmware_model.design import rate_bound
    n2 = rate_bound(J=J, rho=rho, k_theta=k, torque_max=1.0)
    sys_ = signal.lti([1.0, 0.0], [J, rho, k])
    decay = rho / (2 * J) if rho / (2 * J) < math.sqrt(k / J) else \
        rho / (2 * J) - math.sqrt((rho / (2 * J)) ** 2 - k / J)
    t = np.linspace(0.0, 30.0 / decay, 200001)
    _, g = signal.impulse(sys_, T=t)
    assert n2 == pytest.approx(np.trapezoid(np.abs(g), t), rel=2e-3)
    u = np.sign(g[::-1])                          # the worst torque for the rate at t[-1]
    _, y, _ = signal.lsim(sys_, u, t)
    assert abs(y[-1]) == pytest.approx(n2, rel=2e-3)
    assert np.abs(y).max() <= n2 * (1 + 1e-6)
