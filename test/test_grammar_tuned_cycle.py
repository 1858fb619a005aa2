"""Tuned limit cycles R = f(theta): eq_PushCycle, its exact Lyapunov function, saturation, plain word cycles."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from agv_graph_control.patterns.pattern_field import observed_cycle, same_cycle
from agv_graph_control.patterns.tuned_cycle import (BumpProfile, cycle_lyapunov, saturate_at_boundary,
                                                   tuned_radial_rate, word_cycle)
from agv_graph_control.sim.batch import random_starts
from agv_graph_control.sim.semiflow import simulate


def sin_profile(theta):
    return 1.0 - 0.3 * np.sin(theta) ** 2


def sin_profile_derivative(theta):
    return -0.6 * np.sin(theta) * np.cos(theta)


def test_u_is_logistic_for_any_angular_law():
    omega = 0.5

    def rhs(t, z):
        R, th = z
        thdot = omega * (1.0 + 0.5 * np.cos(3 * th))     # a non-constant angular law
        f = sin_profile(th)
        return [tuned_radial_rate(R, f, sin_profile_derivative(th) * thdot), thdot]

    for R0, th0 in [(0.05, 0.3), (0.5, 2.0), (0.95, 4.0)]:
        sol = solve_ivp(rhs, (0, 20), [R0, th0], rtol=1e-11, atol=1e-13, dense_output=True)
        t = np.linspace(0, 20, 201)
        R, th = sol.sol(t)
        u = R / sin_profile(th)
        u0 = R0 / sin_profile(th0)
        logistic = u0 * np.exp(t) / (1 - u0 + u0 * np.exp(t))
        assert np.max(np.abs(u - logistic)) < 1e-8
        V = cycle_lyapunov(R, sin_profile(th))
        assert np.all(np.diff(V) <= 1e-9)  # the ODE solution is accurate to ~1e-10


def test_e8_boundary_not_invariant_without_saturation():
    # MATH.md E8: f = 1 - 0.3 sin^2, omega = 0.5: Rdot(1, -0.3) = 0.0601 > 0
    th = -0.3
    rdot = tuned_radial_rate(1.0, sin_profile(th), sin_profile_derivative(th) * 0.5)
    assert rdot == pytest.approx(0.0601, abs=5e-5)
    assert saturate_at_boundary(1.0, rdot) == 0.0
    assert saturate_at_boundary(0.99, rdot) == rdot


def test_bump_profile_values_and_overlap_check():
    prof = BumpProfile([0.0, np.pi], 1.05, base=0.85, width=0.2)
    assert prof(0.0) == pytest.approx(1.05) and prof(np.pi / 2) == pytest.approx(0.85)
    h = 1e-6
    for th in (0.05, 0.15, np.pi - 0.1):
        assert prof.derivative(th) == pytest.approx((prof(th + h) - prof(th - h)) / (2 * h), abs=1e-6)
    with pytest.raises(ValueError, match="bumps overlap"):
        BumpProfile([0.0, 0.3], 1.05, width=0.2)


@pytest.mark.slow
@pytest.mark.parametrize("word", ["(x1)(y2)(x3)(y1)(x2)(y3)", pytest.param("(x1)(x3)(x2)", marks=pytest.mark.extended),
                                  pytest.param("(y3)(x2)(y1)(x3)", marks=pytest.mark.extended)])
def test_plain_tuned_cycle_docks_a_single_dock_word(word):
    fld = word_cycle(word, omega=0.5)
    ix, a, iy, b = random_starts(3, 2)
    # 34 time units: every start has docked the word twice at its lap 4 pi by 28.1 (measured).
    res = simulate(fld, ix, a, iy, b, 34.0, max_step=0.02)
    assert not res.collided.any()
    assert (res.a <= 1.0).all() and (res.b <= 1.0).all()
    for ev in res.events:
        cycle, period = observed_cycle(ev)
        assert same_cycle(cycle, fld_word(word))
        assert period == pytest.approx(2 * np.pi / 0.5, abs=1e-6)


def fld_word(word):
    from agv_graph_control.grammar.words import parse_monotone
    return parse_monotone(word)


def test_plain_tuned_cycle_refuses_double_docks():
    with pytest.raises(ValueError, match=r"\(x1y2\), \(x2y1\) are double"):
        word_cycle("(x1y2)(x2y1)")
