"""Property tests of refsim.analysis: error bars, steady-state detection and fits."""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scipy.optimize import brentq
from scipy.signal import lfilter

from refsim import analysis as an
from refsim import theory as th

pytestmark = pytest.mark.property
FAST = settings(max_examples=30, deadline=None, derandomize=True)

pos = lambda lo, hi: st.floats(lo, hi, allow_nan=False, allow_infinity=False)  # noqa: E731


def ar1(rng, n, phi, sigma=1.0):
    """Stationary AR(1) series with marginal standard deviation sigma."""
    e = rng.normal(0.0, sigma * np.sqrt(1 - phi ** 2), n)
    return lfilter([1.0], [1.0, -phi], e, zi=[phi * rng.normal(0.0, sigma)])[0]


def ar1_stderr(n, phi, sigma=1.0):
    """Asymptotic standard error of the mean of AR(1): sigma sqrt((1+phi)/((1-phi) n))."""
    return sigma * np.sqrt((1 + phi) / ((1 - phi) * n))


# --------------------------------------------------------------------------- blocking
@pytest.mark.property
def test_block_average_covers_true_mean_at_nominal_rate():
    # 300 AR(1) series, phi = 0.9, n = 4096: fraction with |mean| < 1.96 stderr in [0.88, 0.99],
    # and the mean stderr within [0.85, 1.10] of the exact value.
    rng = np.random.default_rng(20240601)
    n, phi = 4096, 0.9
    ests = [an.block_average(ar1(rng, n, phi)) for _ in range(300)]
    inside = np.mean([abs(e.mean) < 1.96 * e.stderr for e in ests])
    assert 0.88 <= inside <= 0.99
    ratio = np.mean([e.stderr for e in ests]) / ar1_stderr(n, phi)
    assert 0.85 <= ratio <= 1.10
    # n_eff ~ n / tau_int = n (1-phi)/(1+phi) ~ 216; loose band [120, 330]
    assert 120 <= np.median([e.n_eff for e in ests]) <= 330


@pytest.mark.property
@FAST
@given(seed=st.integers(0, 2 ** 32 - 1), n=st.integers(1024, 8192))
def test_block_average_white_noise(seed, n):
    # uncorrelated data: stderr within 40% of sigma/sqrt(n).  The rule takes blocks with
    # B^3 > 2n, leaving >= 64 blocks here: rel. sd of the stderr <= 9%, so 40% is > 4 sd.
    x = np.random.default_rng(seed).normal(3.0, 2.0, n)
    e = an.block_average(x)
    assert e.mean == pytest.approx(x.mean(), rel=1e-15) and not e.naive
    assert abs(e.stderr / (2.0 / np.sqrt(n)) - 1) < 0.4


@pytest.mark.property
@FAST
@given(x=st.lists(pos(-1e3, 1e3), min_size=2, max_size=15))
def test_block_average_short_series_is_naive(x):
    # < 16 points: naive stderr std(ddof=1)/sqrt(n), flagged; rtol 1e-12
    e = an.block_average(x)
    x = np.asarray(x)
    assert e.naive
    assert e.stderr == pytest.approx(x.std(ddof=1) / np.sqrt(x.size), rel=1e-12, abs=1e-300)


@pytest.mark.property
def test_block_average_constant_and_bad_input():
    # a constant series has zero error; bad input raises naming the argument
    assert an.block_average(np.full(100, 2.5)) == (2.5, 0.0, 100.0, False)
    with pytest.raises(ValueError, match="^x "):
        an.block_average([1.0])
    with pytest.raises(ValueError, match="^x "):
        an.block_average([1.0, np.nan, 2.0])


@pytest.mark.property
@pytest.mark.parametrize("phi, seed", [(0.0, 1), (0.5, 2), (0.9, 3)])
def test_integrated_autocorrelation_time_ar1(phi, seed):
    # tau_int = (1+phi)/(1-phi) for AR(1); n = 2^17 gives rel. sd ~ sqrt(4*5*tau/n) <= 5.4%:
    # tolerance 20% (about 4 sd).
    x = ar1(np.random.default_rng(seed), 2 ** 17, phi)
    tau = an.integrated_autocorrelation_time(x)
    assert tau == pytest.approx((1 + phi) / (1 - phi), rel=0.2)
    # consistent with blocking: n_eff ~ n / tau within 30%
    assert an.block_average(x).n_eff == pytest.approx(x.size / tau, rel=0.3)


# --------------------------------------------------------------------------- steady state
def _transient(rng, n, tau, amp, phi, mu=5.0):
    t = np.arange(n)
    return mu + amp * np.exp(-t / tau) + ar1(rng, n, phi)


@pytest.mark.property
def test_detect_steady_finds_the_switch_point():
    # x = mu + A exp(-t/tau) + AR(1)(phi=0.9, sigma=1): MSER cuts where the transient is about
    # the noise level, t_sw = tau ln(A/sigma).  Tolerance for all 20 series:
    # t_sw - 1.25 tau <= start <= t_sw + 3 tau (over 1000 series the range was [-0.93, +2.75] tau;
    # cutting late only wastes data, cutting early leaves bias, hence the asymmetry).
    rng = np.random.default_rng(7)
    n, tau, amp = 20000, 200.0, 10.0
    t_sw = tau * np.log(amp)
    starts = np.array([an.detect_steady(_transient(rng, n, tau, amp, 0.9)) for _ in range(20)])
    assert np.all((starts >= t_sw - 1.25 * tau) & (starts <= t_sw + 3 * tau)), starts


@pytest.mark.property
def test_detect_steady_not_fooled_by_correlated_noise():
    # a stationary AR(1) series (phi = 0.9, tau_int = 19) is kept almost whole:
    # start <= 5% of the series for each of 50 series (MSER may cut up to 50%; over 1000
    # series the 99.9th percentile was 1.6% and the maximum 3.6%).
    rng = np.random.default_rng(11)
    starts = [an.detect_steady(ar1(rng, 20000, 0.9)) for _ in range(50)]
    assert max(starts) <= 0.05 * 20000, starts


@pytest.mark.property
@FAST
@given(seed=st.integers(0, 2 ** 32 - 1), t0=st.integers(100, 4000))
def test_detect_steady_step(seed, t0):
    # mean shifts by 5 sigma at t0 in white noise: start in [t0 - 5, t0 + 200] (one batch early
    # at most; late by <= 40 batches, the 99.9th percentile of MSER's scatter is ~35).
    x = np.random.default_rng(seed).normal(size=10000)
    x[:t0] += 5.0
    assert t0 - 5 <= an.detect_steady(x) <= t0 + 200


@pytest.mark.property
def test_detect_steady_takes_the_slowest_observable():
    # 2-D input: the latest start over the rows (exact)
    rng = np.random.default_rng(5)
    a, b = _transient(rng, 5000, 50.0, 10.0, 0.5), _transient(rng, 5000, 300.0, 10.0, 0.5)
    assert an.detect_steady(np.stack([a, b])) == max(an.detect_steady(a), an.detect_steady(b))
    assert an.detect_steady(b) > an.detect_steady(a)



# --------------------------------------------------------------------------- measured transient
def test_relaxation_end_of_a_clean_decay_is_the_closed_form():
    # v = 1 + 0.15 exp(-t / 300): the transient is down to eps = 0.0075 at 300 ln(20) = 898.7;
    # the reading is at most one grid point (ratio 1.026) plus the widening above it, never below
    t = np.arange(0.0, 1500.0, 0.5)
    fit = an.relaxation_end(t, 1.0 + 0.15 * np.exp(-t / 300.0), (20.0, 5000.0), 0.0075)
    exact = 300.0 * np.log(0.15 / 0.0075)
    assert fit.confident and fit.why == ""
    assert exact <= fit.end <= 1.06 * exact
    assert fit.tau_ci[0] <= 300.0 <= fit.tau_ci[1] and fit.tau_ci[1] / fit.tau_ci[0] < 1.1
    # the best grid point is within 1.3 % of 300: v_inf and A to that accuracy of the decay
    assert fit.v_inf == pytest.approx(1.0, abs=5e-4) and fit.amplitude == pytest.approx(0.15, rel=2e-2)


@pytest.mark.property
def test_relaxation_end_leaves_at_most_twice_eps_on_correlated_noise():
    # 24 series 1 + 0.15 exp(-t/300) + AR(1) (correlation time 20, sigma 1 % of v, i.e. at eps 1.3x
    # the allowed transient): every confident reading leaves at most 2 eps of the transient (the
    # interval's latest end), and the series of five decay times is read in most cases
    rng = np.random.default_rng(7)
    t = np.arange(0.0, 1500.0, 1.0)
    left, read = [], 0
    for _ in range(24):
        v = 1.0 + 0.15 * np.exp(-t / 300.0) + ar1(rng, t.size, np.exp(-1 / 20), 0.01)
        fit = an.relaxation_end(t, v, (20.0, 5000.0), 0.0075)
        if fit.confident:
            read += 1
            left.append(0.15 * np.exp(-fit.end / 300.0))
    assert read >= 18
    assert max(left) <= 2 * 0.0075


def test_relaxation_end_says_why_it_cannot_read():
    t = np.arange(0.0, 400.0, 0.5)
    short = an.relaxation_end(t, 1.0 + 0.15 * np.exp(-t / 300.0), (20.0, 5000.0), 0.0075)
    assert not short.confident and "shorter than 2 decay times" in short.why and np.isnan(short.end)
    rng = np.random.default_rng(1)
    t = np.arange(0.0, 3000.0, 0.5)
    flat = an.relaxation_end(t, 1.0 + 1e-3 * rng.normal(size=t.size), (20.0, 5000.0), 0.0075)
    assert not flat.confident and "not bounded" in flat.why
    with pytest.raises(ValueError, match="tau_range"):
        an.relaxation_end(t, t, (5.0, 1.0), 0.01)
    with pytest.raises(ValueError, match="eps"):
        an.relaxation_end(t, t, (1.0, 5.0), 0.0)
    with pytest.raises(ValueError, match="one shape"):
        an.relaxation_end(t, t[:-1], (1.0, 5.0), 0.01)
    with pytest.raises(ValueError, match="at least 16"):
        an.relaxation_end(t[:10], t[:10], (1.0, 5.0), 0.01)


@pytest.mark.property
def test_steady_mean_covers_true_mean():
    # 200 transient + AR(1) series: the true stationary mean lies within 1.96 stderr of the
    # steady mean in a fraction in [0.85, 1.0] (residual transient bias lowers the nominal 0.95;
    # 0.91 measured over 1000 series, binomial sd here 0.02).
    rng = np.random.default_rng(13)
    hits = []
    for _ in range(200):
        est, start = an.steady_mean(_transient(rng, 8192, 100.0, 10.0, 0.9, mu=5.0))
        hits.append(abs(est.mean - 5.0) < 1.96 * est.stderr)
        assert 0 < start < 4096
    assert 0.85 <= np.mean(hits) <= 1.0


# --------------------------------------------------------------------------- parabola
@pytest.mark.property
@FAST
@given(vm=pos(0.01, 10.0), y0=pos(-0.2, 0.2), half=pos(0.5, 5.0), npts=st.integers(5, 60))
def test_fit_parabola_exact(vm, y0, half, npts):
    # v = vm (1 - ((y - y0)/half)^2): coefficients, vertex, zeros exact to rtol 1e-9;
    # deviation < 1e-12.
    y = np.linspace(-1, 1, npts) * half * 0.9
    v = vm * (1 - ((y - y0) / half) ** 2)
    fit = an.fit_parabola(y, v)
    c = (vm * (1 - y0 ** 2 / half ** 2), 2 * vm * y0 / half ** 2, -vm / half ** 2)
    np.testing.assert_allclose(fit.coeffs, c, rtol=1e-9, atol=1e-12 * vm)
    assert fit.v_max == pytest.approx(vm, rel=1e-9)
    assert fit.y_vertex == pytest.approx(y0, abs=1e-9 * half)
    np.testing.assert_allclose(fit.zeros, (y0 - half, y0 + half), rtol=1e-9, atol=1e-9 * half)
    assert fit.width == pytest.approx(2 * half, rel=1e-9)
    assert fit.deviation < 1e-12
    # equal weights change nothing (rtol 1e-9)
    np.testing.assert_allclose(an.fit_parabola(y, v, sigma=np.full(npts, 0.1)).coeffs, c, rtol=1e-9,
                               atol=1e-12 * vm)


@pytest.mark.property
@FAST
@given(vm=pos(0.1, 10.0), eps=pos(1e-4, 0.1), npts=st.integers(8, 80))
def test_fit_parabola_deviation_of_known_sinusoid(vm, eps, npts):
    # On a symmetric grid, s(y) = sin(kappa y) is odd (orthogonal to 1 and y^2); kappa is chosen
    # so that sum y s(y) = 0 (discrete tan(kappa h) = kappa h).  Then the fit is the parabola P itself
    # and deviation = eps rms(s) / max|P| exactly (rtol 1e-8).
    h = 1.0
    y = np.linspace(-h, h, npts)
    kappa = brentq(lambda k: np.sum(y * np.sin(k * y)), 3.5 / h, 5.5 / h)
    p = vm * (1 - (y / (1.2 * h)) ** 2)
    s = np.sin(kappa * y)
    fit = an.fit_parabola(y, p + eps * s)
    assert fit.deviation == pytest.approx(eps * np.sqrt(np.mean(s ** 2)) / np.max(np.abs(p)), rel=1e-8)
    assert fit.v_max == pytest.approx(vm, rel=1e-8)


@pytest.mark.property
def test_deviation_from_parabola_same_max():
    # figure 5 comparison: 0 for the parabola itself (abs 1e-15); for the power-law profile (9)
    # with n = 1/2 the known value RMS(v-P)/v_m = sqrt(mean((eta^2 - eta^3)^2)) on the grid (rtol 1e-12).
    y = np.linspace(-0.5, 0.5, 41)
    p = 2.0 * (1 - (2 * y) ** 2)
    assert an.deviation_from_parabola_same_max(y, p, 1.0) < 1e-15
    v = th.poiseuille_profile(y, 1.0, 1.0, 1.0, 0.5)
    eta = np.abs(2 * y)
    expected = np.sqrt(np.mean((eta ** 2 - eta ** 3) ** 2))
    assert an.deviation_from_parabola_same_max(y, v, 1.0) == pytest.approx(expected, rel=1e-12)


# --------------------------------------------------------------------------- power law
@pytest.mark.property
@FAST
@given(n=pos(0.2, 3.0), M=pos(0.05, 20.0), w=pos(0.5, 60.0), k=st.integers(3, 10))
def test_fit_power_law_exact_without_noise(n, M, w, k):
    # noiseless v_av(f_p) from (10): n and M recovered to rtol 1e-10
    f_p = np.geomspace(1e-3, 1e-1, k)
    fit = an.fit_power_law(f_p, th.v_average(f_p, w, M, n), w)
    assert fit.n == pytest.approx(n, rel=1e-10) and fit.M == pytest.approx(M, rel=1e-10)
    assert fit.n_err == pytest.approx(0, abs=1e-8 * n)


@pytest.mark.property
@pytest.mark.parametrize("weighted", [False, True])
def test_fit_power_law_interval_coverage(weighted):
    # multiplicative log-normal noise (5%), 200 datasets of 6 forces in the paper's range
    # (w ~ 59, f_p ~ 1e-4): the 95% intervals of n and M contain the truth in a fraction in
    # [0.88, 0.99], and the delta-method errors (root mean square over datasets, as the residual
    # variance is unbiased) match the spread of the estimates within 20%.
    rng = np.random.default_rng(99 + weighted)
    n, M, w, sig = 0.7, 0.28, 58.8, 0.05
    f_p = np.geomspace(2e-5, 2e-4, 6)
    v0 = th.v_average(f_p, w, M, n)
    fits = []
    for _ in range(200):
        v = v0 * np.exp(rng.normal(0, sig, f_p.size))
        fits.append(an.fit_power_law(f_p, v, w, v_err=sig * v if weighted else None))
    assert 0.88 <= np.mean([f.n_ci[0] <= n <= f.n_ci[1] for f in fits]) <= 0.99
    assert 0.88 <= np.mean([f.M_ci[0] <= M <= f.M_ci[1] for f in fits]) <= 0.99
    ln_m = np.log([f.M for f in fits])
    rms = lambda a: np.sqrt(np.mean(np.square(a)))  # noqa: E731
    assert rms([f.M_err / f.M for f in fits]) == pytest.approx(np.std(ln_m, ddof=1), rel=0.2)
    assert rms([f.n_err for f in fits]) == pytest.approx(np.std([f.n for f in fits], ddof=1), rel=0.2)


@pytest.mark.property
def test_fit_power_law_bad_input():
    with pytest.raises(ValueError, match="^f_p "):
        an.fit_power_law([1.0, 2.0], [1.0, 2.0], 1.0)       # 2 points, no errors
    with pytest.raises(ValueError, match="^v_av "):
        an.fit_power_law([1.0, 2.0, 3.0], [1.0, -2.0, 3.0], 1.0)


# --------------------------------------------------------------------------- small helpers
@pytest.mark.property
@FAST
@given(mu=pos(0.1, 10), mu0=pos(0.1, 10), e=pos(0, 1), e0=pos(0, 1))
def test_relative_viscosity_first_order_propagation(mu, mu0, e, e0):
    # error equals |grad r| . (e, e0) in quadrature, gradient by central differences (rtol 1e-6)
    r, err = an.relative_viscosity(mu, e, mu0, e0)
    assert r == pytest.approx(mu / mu0, rel=1e-14)
    h = 1e-6
    d_mu = (an.relative_viscosity(mu * (1 + h), 0, mu0, 0)[0] - an.relative_viscosity(mu * (1 - h), 0, mu0, 0)[0]) / (2 * h * mu)
    d_mu0 = (an.relative_viscosity(mu, 0, mu0 * (1 + h), 0)[0] - an.relative_viscosity(mu, 0, mu0 * (1 - h), 0)[0]) / (2 * h * mu0)
    assert err == pytest.approx(np.hypot(d_mu * e, d_mu0 * e0), rel=1e-6, abs=1e-300)


@pytest.mark.property
@FAST
@given(v=st.lists(pos(-1e3, 1e3), min_size=1, max_size=10))
def test_mean_std_over_seeds(v):
    # numpy mean and std(ddof=1), rtol 1e-12; one run -> std is NaN
    s = an.mean_std_over_seeds(v)
    assert s.n == len(v) and s.mean == pytest.approx(np.mean(v), rel=1e-12, abs=1e-9)
    if len(v) == 1:
        assert np.isnan(s.std)
    else:
        assert s.std == pytest.approx(np.std(v, ddof=1), rel=1e-12, abs=1e-9)
