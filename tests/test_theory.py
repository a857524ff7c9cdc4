"""Property tests of refsim.theory: the closed forms of section 2 and the scaling laws of 3.3."""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scipy.integrate import quad

from refsim import theory as th

pytestmark = pytest.mark.property
FAST = settings(max_examples=40, deadline=None, derandomize=True)

pos = lambda lo, hi: st.floats(lo, hi, allow_nan=False, allow_infinity=False)  # noqa: E731


def _quad_profile(y, w, f_p, M, n):
    """v(y) of eq. (6) by quadrature, with F^{-1}(tau) = sign(tau) |tau/M|^(1/n) from (8)."""
    finv = lambda s: np.sign(-f_p * s) * abs(f_p * s / M) ** (1 / n)  # noqa: E731
    return quad(finv, w / 2, y, epsabs=0, epsrel=1e-13, limit=200)[0]


@pytest.mark.property
@FAST
@given(n=pos(0.2, 3.0), M=pos(0.1, 10.0), f_p=pos(0.1, 10.0), w=pos(0.5, 5.0), eta=pos(-1.0, 1.0))
def test_closed_forms_9_10_match_quadrature_of_6_7(n, M, f_p, w, eta):
    # (9), (10) against numerical integration of (6), (7); tolerance rtol 1e-8.
    y = eta * w / 2
    assert th.poiseuille_profile(y, w, f_p, M, n) == pytest.approx(
        _quad_profile(abs(y), w, f_p, M, n), rel=1e-8, abs=1e-12 * th.v_max(f_p, w, M, n))
    vm = _quad_profile(0.0, w, f_p, M, n)
    vav = 2 / w * quad(lambda s: _quad_profile(s, w, f_p, M, n), 0, w / 2, epsabs=0, epsrel=1e-12)[0]
    assert th.v_max(f_p, w, M, n) == pytest.approx(vm, rel=1e-8)
    assert th.v_average(f_p, w, M, n) == pytest.approx(vav, rel=1e-8)
    # v_av / v_m = (n+1)/(2n+1), rtol 1e-12
    assert th.v_average(f_p, w, M, n) / th.v_max(f_p, w, M, n) == pytest.approx(
        (n + 1) / (2 * n + 1), rel=1e-12)


@pytest.mark.property
@FAST
@given(n=pos(0.2, 3.0), w=pos(0.5, 5.0))
def test_profile_shape(n, w):
    # zero at the walls, v_max at the centre, even in y; exact up to rounding (abs 1e-12 v_max).
    vm = th.v_max(1.0, w, 1.0, n)
    y = np.linspace(-w / 2, w / 2, 101)
    v = th.poiseuille_profile(y, w, 1.0, 1.0, n)
    assert abs(v[0]) <= 1e-12 * vm and abs(v[-1]) <= 1e-12 * vm
    assert v[50] == pytest.approx(vm, rel=1e-12)
    np.testing.assert_allclose(v, v[::-1], rtol=0, atol=1e-12 * vm)
    assert np.all(np.diff(v[:51]) > 0)


@pytest.mark.property
@pytest.mark.parametrize("kwargs, name", [
    (dict(y=0.0, w=1.0, f_p=1.0, M=1.0, n=0.0), "n"),
    (dict(y=0.0, w=1.0, f_p=1.0, M=1.0, n=-1.0), "n"),
    (dict(y=0.0, w=0.0, f_p=1.0, M=1.0, n=1.0), "w"),
    (dict(y=0.0, w=1.0, f_p=1.0, M=-2.0, n=1.0), "M"),
    (dict(y=0.6, w=1.0, f_p=1.0, M=1.0, n=1.0), "y"),
])
def test_profile_rejects_bad_input(kwargs, name):
    # a bad argument is named in the ValueError
    with pytest.raises(ValueError, match=rf"^{name} "):
        th.poiseuille_profile(**kwargs)


@pytest.mark.property
@FAST
@given(n=pos(0.2, 3.0), M=pos(0.1, 10.0), w=pos(0.5, 5.0), f_p=pos(0.1, 10.0))
def test_11_and_13_invert_each_other(n, M, w, f_p):
    # (13) inverted by consistency_from_fit; (11) and (13) reproduce (10); rtol 1e-10.
    C = th.power_law_intercept(M, n, w)
    n2, M2 = th.consistency_from_fit(1 / n, C, w)
    assert n2 == pytest.approx(n, rel=1e-10) and M2 == pytest.approx(M, rel=1e-10)
    v = th.v_average(f_p, w, M, n)
    assert np.log(v) == pytest.approx(C + np.log(f_p) / n, rel=1e-10, abs=1e-10)
    assert th.generalized_consistency(M, n, w) * v ** n == pytest.approx(f_p, rel=1e-10)


@pytest.mark.property
@FAST
@given(mu=pos(0.01, 10.0), w=pos(0.5, 5.0), f_p=pos(0.1, 10.0))
def test_12_is_10_at_n_1(mu, w, f_p):
    # mu_s of (12) from v_av of (10) with n = 1 returns mu; rtol 1e-12.
    assert th.effective_viscosity(f_p, w, th.v_average(f_p, w, mu, 1.0)) == pytest.approx(mu, rel=1e-12)


@pytest.mark.property
def test_generalized_consistency_limits_in_half_width_units():
    # w = 2: M_p = 3 mu at n = 1 (rtol 1e-14); M_p -> tau_0 = M as n -> 0, monotonically
    # (M_p/M - 1 ~ n ln(1/n): < 2e-5 at n = 1e-6).
    assert th.generalized_consistency(0.7, 1.0, 2.0) == pytest.approx(2.1, rel=1e-14)
    gaps = [th.generalized_consistency(1.3, n, 2.0) / 1.3 - 1 for n in (1e-2, 1e-4, 1e-6)]
    assert gaps[0] > gaps[1] > gaps[2] > 0 and gaps[2] < 2e-5


@pytest.mark.property
def test_einstein_fit34_density_reynolds():
    # eq. (1), (34), (33), (27): exact arithmetic, rtol 1e-14 / 1e-12.
    c = np.array([0.0, 0.1, 0.3])
    np.testing.assert_allclose(th.einstein(c), 1 + 2 * c, rtol=1e-14)
    np.testing.assert_allclose(th.einstein(c, dim=3), 1 + 2.5 * c, rtol=1e-14)
    assert th.fit34(0.3) == pytest.approx(1 + 0.6 + 28.5 * 0.027, rel=1e-14)
    assert th.fit34(1e-3) - th.einstein(1e-3) == pytest.approx(28.5e-9, rel=1e-6)  # O(c^3)
    with pytest.raises(ValueError, match="dim"):
        th.einstein(0.1, dim=1)
    with pytest.raises(ValueError, match="^c "):
        th.fit34(-0.1)
    assert th.suspension_density(0.09, 1000, 2.0, 10, 10.0) == pytest.approx((90 + 20) / 100, rel=1e-14)
    rho, g, w, mu = 1.1, 2e-4, 60.0, 0.42
    re = rho * th.v_max(rho * g, w, mu) * w / mu          # first form of (27) with (9)
    assert th.reynolds(rho, g, w, mu) == pytest.approx(re, rel=1e-12)


@pytest.mark.property
@FAST
@given(w=pos(0.5, 5.0), g=pos(1e-4, 10.0), nu=pos(0.01, 10.0), eta=pos(-0.95, 0.95))
def test_startup_profile_limits(w, g, nu, eta):
    y = eta * w / 2
    steady = th.poiseuille_profile(y, w, g, nu, 1.0)            # (9), f_p/M = g/nu
    vm = g * w ** 2 / (8 * nu)
    t_late = 10 * w ** 2 / nu                                  # exp(-pi^2 * 10) ~ 1e-43
    assert th.startup_profile(y, t_late, w, g, nu) == pytest.approx(steady, rel=1e-12, abs=1e-14 * vm)
    # t = 0: the truncated series leaves < ~1/(2 n_terms)^3 of v_max; tolerance 1e-6 v_max
    assert abs(th.startup_profile(y, 0.0, w, g, nu)) <= 1e-6 * vm


@pytest.mark.property
@FAST
@given(w=pos(0.5, 5.0), g=pos(1e-3, 10.0), nu=pos(0.01, 10.0), eta=pos(-0.8, 0.8), tau=pos(0.02, 1.0))
def test_startup_profile_solves_the_pde(w, g, nu, eta, tau):
    # u_t - nu u_yy - g = 0 by central differences (O(h^2) error); tolerance 1e-4 g.
    y, t = eta * w / 2, tau * w ** 2 / nu
    h, dt = 1e-3 * w, 1e-5 * w ** 2 / nu
    u = lambda yy, tt: th.startup_profile(yy, tt, w, g, nu)  # noqa: E731
    u_t = (u(y, t + dt) - u(y, t - dt)) / (2 * dt)
    u_yy = (u(y + h, t) - 2 * u(y, t) + u(y - h, t)) / h ** 2
    assert abs(u_t - nu * u_yy - g) <= 1e-4 * g


@pytest.mark.property
def test_startup_profile_vectorized_and_validated():
    # array y gives the element-wise values (exact), bad t / y raise naming the argument
    y = np.linspace(-0.5, 0.5, 7)
    np.testing.assert_array_equal(th.startup_profile(y, 0.3, 1.0, 1.0, 1.0),
                                  [th.startup_profile(v, 0.3, 1.0, 1.0, 1.0) for v in y])
    with pytest.raises(ValueError, match="^t "):
        th.startup_profile(0.0, -1.0, 1.0, 1.0, 1.0)
    with pytest.raises(ValueError, match="^y "):
        th.startup_profile(0.7, 1.0, 1.0, 1.0, 1.0)


@pytest.mark.property
@FAST
@given(n0=st.integers(100, 10 ** 6), n1=st.integers(100, 10 ** 6), a=pos(0.05, 2.0), m=pos(0.01, 2.0),
       f=pos(0.01, 2.0), g=pos(1e-6, 1e-2), mu=pos(0.01, 2.0))
def test_scaling_laws_keep_size_density_sound_speed_and_re(n0, n1, a, m, f, g, mu):
    # (21), (22), (25), (28): invariants preserved to rtol 1e-12.
    s = th.scale_pd(a, m, f, g, n0, n1)
    mu1 = mu * th.pd_viscosity_scale(n0, n1)
    w0, w1 = np.sqrt(n0) * a, np.sqrt(n1) * s["a"]
    assert w1 == pytest.approx(w0, rel=1e-12)
    assert s["m"] / s["a"] ** 2 == pytest.approx(m / a ** 2, rel=1e-12)
    assert th.sound_speed(s["f"], s["a"], s["m"]) == pytest.approx(th.sound_speed(f, a, m), rel=1e-12)
    re0 = th.reynolds(m / a ** 2, g, w0, mu)
    assert th.reynolds(s["m"] / s["a"] ** 2, s["g"], w1, mu1) == pytest.approx(re0, rel=1e-12)
    # (26): mu ~ f t*/a scales exactly as (25)
    ratio = (s["f"] * th.t_star(s["m"], s["a"], s["f"]) / s["a"]) / (f * th.t_star(m, a, f) / a)
    assert ratio == pytest.approx(th.pd_viscosity_scale(n0, n1), rel=1e-12)
    sph = th.scale_sph(a, m, n0, n1)
    assert (sph["a"], sph["m"]) == (pytest.approx(s["a"], rel=1e-15), pytest.approx(s["m"], rel=1e-15))


@pytest.mark.property
def test_paper_numbers():
    # (30), (26): v_s = sqrt(6 f a / m) = 2.449 (paper: 2.45), t* = 0.7695 (design notes); rtol 1e-3
    assert th.sound_speed(0.3, 0.3, 0.09) == pytest.approx(2.449, rel=1e-3)
    assert th.t_star(0.09, 0.3, 0.3) == pytest.approx(0.7695, rel=1e-3)
    assert th.t_star(0.09, 0.3, 0.3) * th.sound_speed(0.3, 0.3, 0.09) == pytest.approx(2 * np.pi * 0.3, rel=1e-12)
    with pytest.raises(ValueError, match="^n1 "):
        th.scale_pd(0.3, 0.09, 0.3, 1e-4, 100, 0)
