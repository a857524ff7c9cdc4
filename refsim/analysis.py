"""From time series and profiles to numbers with honest error bars (section 4 of the paper).

Size: a library of independent estimators, each a function with its own tests and citation; its
length is a count of estimators, not one tangled idea.

* :func:`block_average` - mean and standard error of a correlated series (Flyvbjerg-Petersen
  blocking, plateau chosen by the rule of Lee et al. 2011).
* :func:`integrated_autocorrelation_time` - Sokal's windowed estimator, FFT based.
* :func:`detect_steady`, :func:`steady_mean` - end of the transient by MSER-5, then blocking.
* :func:`relaxation_end` - end of a start-up transient measured by fitting its exponential decay.
* :func:`fit_parabola` - parabolicity of a velocity profile (figure 5) and the no-slip planes.
* :func:`fit_power_law` - behaviour and consistency indices n, M from eq. (13).
* :func:`relative_viscosity`, :func:`mean_std_over_seeds` - figure 6 and 7 numbers.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from scipy import stats

from .theory import consistency_from_fit

__all__ = [
    "Estimate", "block_average", "integrated_autocorrelation_time", "detect_steady",
    "steady_mean", "RelaxationFit", "relaxation_end", "ParabolaFit", "fit_parabola", "deviation_from_parabola_same_max",
    "PowerLawFit", "fit_power_law", "relative_viscosity", "SeedStats", "mean_std_over_seeds",
]


def _series(name, x, min_len=2):
    x = np.asarray(x, dtype=float)
    if x.ndim != 1 or x.size < min_len:
        raise ValueError(f"{name} must be a 1-D array with at least {min_len} points, got shape {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError(f"{name} must be finite, got {x[~np.isfinite(x)][0]!r}")
    return x


# --------------------------------------------------------------------------- time series
class Estimate(NamedTuple):
    """Mean of a series with its standard error.

    n_eff = var(x) / stderr^2 is the number of effectively independent samples;
    ``naive`` is True when the series was too short to block (< 16 points) and
    stderr is the uncorrelated value std(x, ddof=1)/sqrt(n).
    """
    mean: float
    stderr: float
    n_eff: float
    naive: bool = False


def block_average(x):
    """Mean and standard error of a correlated stationary series by blocking.

    Flyvbjerg & Petersen, J. Chem. Phys. 91, 461 (1989): the series is repeatedly halved
    by averaging neighbour pairs (an odd last point is dropped); at level k (block size
    B = 2^k, n_k blocks of variance s_k^2, ddof=0) the error estimate is
    e_k = sqrt(s_k^2 / (n_k - 1)).  It rises with k and levels off (the plateau) once the
    blocks are longer than the correlation time.

    Plateau rule: Lee et al., Phys. Rev. E 83, 066706 (2011) (as in the ``pyblock`` package):
    the optimal level is the smallest k from which on every level satisfies
    B^3 > 2 n (e_k / e_0)^4, i.e. blocks long against the correlation time (e_k/e_0)^2
    yet numerous enough for e_k to be precise.  If even the last level fails, the last level
    is used (the series is too short for its correlation time).

    Parameters
    ----------
    x : array_like, 1-D, finite, at least 2 points.

    Returns
    -------
    Estimate
    """
    x = _series("x", x)
    n, mean, var = x.size, float(x.mean()), float(x.var(ddof=1))
    if n < 16:
        return Estimate(mean, float(np.sqrt(var / n)), float(n), naive=True)
    if var == 0.0:
        return Estimate(mean, 0.0, float(n))
    err, b = [], x
    while b.size >= 2:
        err.append(np.sqrt(b.var() / (b.size - 1)))
        b = b[: b.size - b.size % 2]
        b = 0.5 * (b[0::2] + b[1::2])
    err = np.asarray(err)
    block = 2.0 ** np.arange(err.size)
    fails = np.flatnonzero(~(block ** 3 > 2 * n * (err / err[0]) ** 4))
    j = min(fails[-1] + 1, err.size - 1) if fails.size else 0
    se = float(err[j])
    return Estimate(mean, se, var / se ** 2 if se > 0 else float("inf"))


def integrated_autocorrelation_time(x, c=5.0):
    """Integrated autocorrelation time with Sokal's automatic window.

    tau(W) = 1 + 2 sum_{t=1}^{W} rho(t), with rho the normalised autocorrelation (biased
    estimator, FFT); the window W is the smallest one with W >= c tau(W)
    (A. D. Sokal, Monte Carlo Methods in Statistical Mechanics, 1997).  With this
    convention var(mean) = tau var(x) / n, i.e. tau = 1 for white noise.

    Parameters
    ----------
    x : array_like, 1-D, at least 2 points.
    c : float > 0, window constant (5 is the usual choice).

    Returns
    -------
    float, nan for a constant series.
    """
    x = _series("x", x)
    if not c > 0:
        raise ValueError(f"c must be > 0, got {c!r}")
    d = x - x.mean()
    n = d.size
    nfft = 1 << (2 * n - 1).bit_length()
    f = np.fft.rfft(d, nfft)
    acf = np.fft.irfft(f * np.conj(f), nfft)[:n]
    if acf[0] == 0:
        return float("nan")
    taus = 2 * np.cumsum(acf / acf[0]) - 1
    ok = np.arange(n) >= c * taus
    return float(taus[np.argmax(ok)] if ok.any() else taus[-1])


def detect_steady(x, batch=5, max_fraction=0.5):
    """Index where a series becomes stationary, by the MSER-5 rule.

    Marginal standard error rule (White, Simulation 69, 323 (1997); MSER-5: White, Cobb &
    Spratt, WSC 2000): form means Z_1..Z_k of consecutive batches of ``batch`` points and
    choose the truncation d (in batches) minimising

        MSER(d) = sum_{j>d} (Z_j - mean(Z_{d+1..k}))^2 / (k - d)^2,

    i.e. the squared standard error of the mean of what is kept.  The search is limited to
    d <= max_fraction * k: a minimum found at that limit means the series is too short to
    be called steady (for correlated noise it is where random drift can fool the rule).
    MSER cuts where the remaining bias is about the size of the noise: for an exponential
    transient A exp(-t/tau) on noise of standard deviation sigma, near tau ln(A/sigma).

    Parameters
    ----------
    x : array_like, 1-D series, or 2-D (one row per observable, same length): the latest
        start over the rows is returned.  Watch a structural observable as well as the
        centre-of-mass velocity: the proppant arrangement relaxes much more slowly.
    batch : int >= 1, batch size (5 for MSER-5).
    max_fraction : float in (0, 1], largest fraction of the series that may be discarded.

    Returns
    -------
    int, the first index of the stationary part (a multiple of ``batch``).
    """
    x = np.asarray(x, dtype=float)
    if x.ndim == 2:
        return max(detect_steady(row, batch, max_fraction) for row in x)
    x = _series("x", x)
    if int(batch) != batch or batch < 1:
        raise ValueError(f"batch must be an integer >= 1, got {batch!r}")
    if not 0 < max_fraction <= 1:
        raise ValueError(f"max_fraction must lie in (0, 1], got {max_fraction!r}")
    k = x.size // batch
    if k < 4:
        return 0
    z = x[: k * batch].reshape(k, batch).mean(axis=1)
    kept = np.arange(k, 0, -1)                     # k - d for d = 0..k-1
    s1 = np.cumsum(z[::-1])[::-1]                  # sum_{j>=d} Z_j
    s2 = np.cumsum((z * z)[::-1])[::-1]
    mser = (s2 - s1 ** 2 / kept) / kept ** 2
    d_max = min(int(max_fraction * k), k - 2)
    return int(np.argmin(mser[: d_max + 1])) * int(batch)


def steady_mean(x, batch=5, max_fraction=0.5):
    """Mean of the stationary part of a series: :func:`detect_steady` then :func:`block_average`.

    Returns
    -------
    (Estimate, start) : the estimate over x[start:] and the start index.
    """
    start = detect_steady(x, batch, max_fraction)
    return block_average(np.asarray(x, dtype=float)[start:]), start


class RelaxationFit(NamedTuple):
    """The start-up transient ``v(t) = v_inf + A exp(-(t - t0) / tau)`` of :func:`relaxation_end`.

    ``end``: the time from which the transient left is at most ``eps |v_inf|``, the latest over
    the decay times ``tau_ci`` that the series does not rule out (NaN unless ``confident``);
    ``confident``: the series was long enough to see the decay (see :func:`relaxation_end`), else
    ``why`` says what is missing."""
    end: float
    tau: float
    tau_ci: tuple
    amplitude: float
    v_inf: float
    n_eff: float
    confident: bool
    why: str = ""


def relaxation_end(t, v, tau_range, eps, t0=0.0, spans=2.0, confidence=0.95, grid=240, max_points=2000):
    """Measure where a start-up transient ends: fit ``v(t) = v_inf + A exp(-(t - t0) / tau)``.

    The slowest hydrodynamic mode of a channel flow started off its steady profile decays as one
    exponential; its decay time, ``w^2 / (pi^2 nu_s)``, depends on the suspension's viscosity
    ``nu_s``, which is what the run measures, so a bound assumed before the run has to take the
    slowest ``nu_s`` and the largest mismatch possible.  Here both are read off the series itself.

    For each ``tau`` of a geometric grid over ``tau_range`` the best ``(v_inf, A)`` is linear least
    squares (closed form).  The noise is correlated, so the interval of ``tau`` is the set whose
    residual sum of squares lies within ``chi2_1(confidence) / n_eff`` (relative) of the least,
    with ``n_eff = n / tau_int`` the effective number of independent residuals
    (:func:`integrated_autocorrelation_time`), widened
    by one grid point on each side (``grid`` points, ratio ~1.03 for the default range).  The end
    is the latest ``t0 + tau ln(|A| / (eps |v_inf|))`` over that interval (``t0`` when
    ``|A| <= eps |v_inf|``): a conservative reading of the fit.

    The reading is ``confident`` only when the series covers ``spans`` times the largest ``tau`` of
    the interval (the decay is seen, not extrapolated), the interval lies inside ``tau_range``
    (the least-squares minimum is not at a grid end) and ``v_inf`` is nonzero.

    Parameters
    ----------
    t, v : array_like, 1-D, same length (>= 16): sample times (increasing) and values.
    tau_range : (tau_lo, tau_hi), 0 < tau_lo < tau_hi: the decay times to search.
    eps : float > 0, the transient left that is allowed, relative to ``|v_inf|``.
    t0 : float, the start of the transient (the run's start).
    max_points : a longer series is fitted as the means of consecutive blocks of it.

    Returns
    -------
    RelaxationFit
    """
    t = _series("t", t, min_len=16)
    v = _series("v", v, min_len=16)
    if t.shape != v.shape:
        raise ValueError(f"t and v must have one shape, got {t.shape} and {v.shape}")
    lo, hi = map(float, tau_range)
    if not 0 < lo < hi:
        raise ValueError(f"tau_range must be 0 < tau_lo < tau_hi, got {tau_range!r}")
    if not eps > 0:
        raise ValueError(f"eps must be > 0, got {eps!r}")
    if t.size > max_points:                       # means of consecutive blocks: the fit's cost stays bounded
        b = t.size // max_points
        m = (t.size // b) * b
        t, v = t[:m].reshape(-1, b).mean(axis=1), v[:m].reshape(-1, b).mean(axis=1)
    taus = np.geomspace(lo, hi, int(grid))
    e = np.exp(-np.outer(1.0 / taus, t - t0))          # (grid, n)
    n = float(t.size)
    se, see = e.sum(axis=1), (e * e).sum(axis=1)
    sv, sev, svv = float(v.sum()), e @ v, float(v @ v)
    det = n * see - se * se
    ok = det > 1e-12 * n * see
    det = np.where(ok, det, 1.0)
    v_inf = (see * sv - se * sev) / det
    amp = (n * sev - se * sv) / det
    rss = np.where(ok, svv - v_inf * sv - amp * sev, np.inf)
    k = int(np.argmin(rss))
    resid = v - v_inf[k] - amp[k] * e[k]
    tau_int = integrated_autocorrelation_time(resid)
    n_eff = float(min(max(n / tau_int, 1.0), n)) if np.isfinite(tau_int) and tau_int > 0 else n
    rss_min = max(float(rss[k]), 0.0)
    inside = rss <= rss_min * (1.0 + stats.chi2.ppf(confidence, 1) / n_eff) + 1e-300
    idx = np.flatnonzero(inside)
    idx = np.arange(max(idx[0] - 1, 0), min(idx[-1] + 2, len(taus)))   # and the grid's next points: the
    # interval of a nearly noiseless series is narrower than the grid's spacing
    ci = (float(taus[idx[0]]), float(taus[idx[-1]]))
    left = np.abs(amp[idx]) / np.maximum(eps * np.abs(v_inf[idx]), 1e-300)
    ends = t0 + taus[idx] * np.log(np.maximum(left, 1.0))
    why = ""
    if not np.isfinite(rss[k]) or v_inf[k] == 0:
        why = "no decay could be fitted"
    elif idx[0] == 0 or idx[-1] == len(taus) - 1:
        why = f"decay time not bounded within {lo:.4g}-{hi:.4g}"
    elif float(t[-1] - t0) < spans * ci[1]:
        why = f"series of {float(t[-1] - t0):.4g} shorter than {spans:g} decay times ({spans * ci[1]:.4g})"
    confident = not why
    return RelaxationFit(float(ends.max()) if confident else float("nan"), float(taus[k]), ci,
                         float(amp[k]), float(v_inf[k]), n_eff, confident, why)


# --------------------------------------------------------------------------- profiles
@dataclass(frozen=True)
class ParabolaFit:
    """Least-squares parabola v = c0 + c1 y + c2 y^2 through a velocity profile.

    coeffs : (c0, c1, c2); cov : their 3x3 covariance.
    y_vertex, v_max : the vertex (the fitted maximum for c2 < 0).
    zeros : (y_lo, y_hi), the no-slip planes; width = y_hi - y_lo is the hydrodynamic width
        (NaN when the parabola has no real zeros).
    deviation : RMS(v - parabola) / max|parabola| over the data points, a dimensionless
        measure of non-parabolicity (section 4, figure 5); 0 for an exact parabola.
    """
    coeffs: tuple
    cov: np.ndarray
    y_vertex: float
    v_max: float
    zeros: tuple
    width: float
    deviation: float


def fit_parabola(y, v, sigma=None):
    """Fit a parabola to a velocity profile (Newtonian test of section 4, eq. (9) with n = 1).

    Parameters
    ----------
    y : array_like, 1-D, layer positions (at least 3 distinct values).
    v : array_like, same shape, layer velocities.
    sigma : array_like or None, standard errors of v (> 0).  If given, the fit is weighted and
        ``cov`` uses them as absolute errors; otherwise ``cov`` is scaled by the residual variance.

    Returns
    -------
    ParabolaFit
    """
    y, v = _series("y", y, 3), _series("v", v, 3)
    if y.shape != v.shape:
        raise ValueError(f"y and v must have the same shape, got {y.shape} and {v.shape}")
    if np.unique(y).size < 3:
        raise ValueError(f"y must contain at least 3 distinct values, got {np.unique(y).size}")
    X = np.stack([np.ones_like(y), y, y * y], axis=1)
    wts = np.ones_like(y) if sigma is None else 1 / _positive_array("sigma", sigma, y.shape)
    coef, *_ = np.linalg.lstsq(X * wts[:, None], v * wts, rcond=None)
    fitted = X @ coef
    cov = np.linalg.inv((X * wts[:, None] ** 2).T @ X)
    if sigma is None:
        dof = y.size - 3
        cov = cov * (np.sum((v - fitted) ** 2) / dof if dof > 0 else np.nan)
    c0, c1, c2 = (float(c) for c in coef)
    if c2 != 0:
        y_v, v_m = -c1 / (2 * c2), c0 - c1 * c1 / (4 * c2)
    else:
        y_v = v_m = float("nan")
    disc = c1 * c1 - 4 * c2 * c0
    if c2 != 0 and disc >= 0:
        qq = -0.5 * (c1 + np.copysign(np.sqrt(disc), c1))   # numerically stable roots
        roots = sorted([qq / c2, c0 / qq if qq != 0 else qq / c2])
        zeros = (float(roots[0]), float(roots[1]))
    else:
        zeros = (float("nan"), float("nan"))
    scale = np.max(np.abs(fitted))
    dev = float(np.sqrt(np.mean((v - fitted) ** 2)) / scale) if scale > 0 else float("nan")
    return ParabolaFit((c0, c1, c2), cov, float(y_v), float(v_m), zeros,
                       zeros[1] - zeros[0], dev)


def deviation_from_parabola_same_max(y, v, w):
    """Deviation of a profile from the parabola with the same maximum, as drawn in figure 5.

    P(y) = max(v) (1 - (2y/w)^2), y measured from the centre line, walls at +-w/2;
    returns RMS(v - P) / max(v).
    """
    y, v = _series("y", y), _series("v", v)
    if y.shape != v.shape:
        raise ValueError(f"y and v must have the same shape, got {y.shape} and {v.shape}")
    if not w > 0:
        raise ValueError(f"w must be > 0, got {w!r}")
    vm = float(np.max(v))
    if not vm > 0:
        raise ValueError(f"max(v) must be > 0, got {vm!r}")
    p = vm * (1 - (2 * y / w) ** 2)
    return float(np.sqrt(np.mean((v - p) ** 2)) / vm)


def _positive_array(name, a, shape):
    a = np.asarray(a, dtype=float)
    if a.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {a.shape}")
    bad = ~(a > 0)
    if np.any(bad):
        raise ValueError(f"{name} must be > 0, got {a[bad][0]!r}")
    return a


# --------------------------------------------------------------------------- rheology
@dataclass(frozen=True)
class PowerLawFit:
    """Result of :func:`fit_power_law`.

    n, M : behaviour and consistency indices of (8); *_err their standard errors (delta
    method); *_ci the two-sided intervals at ``confidence`` (n_ci maps the interval of A,
    M_ci the delta-method interval of ln M, so both are positive); A, C and their
    covariance ``cov`` (order C, A) from the fit of (13); dof = points - 2.
    """
    n: float
    n_err: float
    n_ci: tuple
    M: float
    M_err: float
    M_ci: tuple
    A: float
    C: float
    cov: np.ndarray
    dof: int
    confidence: float


def fit_power_law(f_p, v_av, w, v_err=None, confidence=0.95):
    """Fit eq. (13), ln v_av = C + A ln f_p, and return n = 1/A and M from C.

    Ordinary least squares when ``v_err`` is None (covariance scaled by the residual variance,
    Student t quantile with N - 2 dof, exact for log-normal noise); otherwise weighted least
    squares with sigma(ln v) = v_err / v_av taken as absolute (normal quantile).

    Parameters
    ----------
    f_p : array_like, driving forces (> 0, at least 2 distinct).
    v_av : array_like, mean velocities (> 0), same shape.
    w : float, channel width used in (13) (> 0).
    v_err : array_like or None, standard errors of v_av (> 0).
    confidence : float in (0, 1).

    Returns
    -------
    PowerLawFit
    """
    f_p, v_av = _series("f_p", f_p), _series("v_av", v_av)
    _positive_array("f_p", f_p, f_p.shape)
    _positive_array("v_av", v_av, f_p.shape)
    if not w > 0:
        raise ValueError(f"w must be > 0, got {w!r}")
    if not 0 < confidence < 1:
        raise ValueError(f"confidence must lie in (0, 1), got {confidence!r}")
    if np.unique(f_p).size < 2:
        raise ValueError("f_p must contain at least 2 distinct values")
    N = f_p.size
    if v_err is None and N < 3:
        raise ValueError(f"f_p needs at least 3 points to estimate errors without v_err, got {N}")
    X = np.stack([np.ones(N), np.log(f_p)], axis=1)
    yv = np.log(v_av)
    wts = np.ones(N) if v_err is None else v_av / _positive_array("v_err", v_err, f_p.shape)
    (C, A), *_ = np.linalg.lstsq(X * wts[:, None], yv * wts, rcond=None)
    cov = np.linalg.inv((X * wts[:, None] ** 2).T @ X)
    if v_err is None:
        cov = cov * np.sum((yv - X @ (C, A)) ** 2) / (N - 2)
        q = stats.t.ppf(0.5 + confidence / 2, N - 2)
    else:
        q = stats.norm.ppf(0.5 + confidence / 2)
    if not A > 0:
        raise ValueError(f"fitted slope A = {A!r} must be > 0 (v_av must grow with f_p)")
    n, M = consistency_from_fit(A, C, w)
    se_A = np.sqrt(cov[1, 1])
    A_lo, A_hi = A - q * se_A, A + q * se_A
    n_ci = (1 / A_hi, 1 / A_lo if A_lo > 0 else np.inf)
    lnM = np.log(M)
    jac = np.array([-1 / A, (np.log(w / 2) - 1 / (2 + A) - lnM) / A])  # d lnM / d(C, A)
    se_lnM = float(np.sqrt(jac @ cov @ jac))
    return PowerLawFit(float(n), float(se_A / A ** 2), (float(n_ci[0]), float(n_ci[1])),
                       float(M), float(M * se_lnM),
                       (float(M * np.exp(-q * se_lnM)), float(M * np.exp(q * se_lnM))),
                       float(A), float(C), cov, N - 2, float(confidence))


def relative_viscosity(mu, mu_err, mu0, mu0_err):
    """Relative viscosity mu/mu0 (figure 6) with first-order propagation of independent errors.

    err = (mu/mu0) sqrt((mu_err/mu)^2 + (mu0_err/mu0)^2).  Accepts scalars or arrays.

    Returns
    -------
    (ratio, err)
    """
    mu, mu0 = np.asarray(mu, dtype=float), np.asarray(mu0, dtype=float)
    mu_err, mu0_err = np.asarray(mu_err, dtype=float), np.asarray(mu0_err, dtype=float)
    for name, a, cond, rng in (("mu", mu, mu > 0, "> 0"), ("mu0", mu0, mu0 > 0, "> 0"),
                               ("mu_err", mu_err, mu_err >= 0, ">= 0"),
                               ("mu0_err", mu0_err, mu0_err >= 0, ">= 0")):
        if not np.all(cond):
            raise ValueError(f"{name} must be {rng}, got {a[~cond].flat[0] if a.ndim else a!r}")
    r = mu / mu0
    err = r * np.hypot(mu_err / mu, mu0_err / mu0)
    return (float(r), float(err)) if r.ndim == 0 else (r, err)


class SeedStats(NamedTuple):
    """Mean, sample standard deviation (ddof=1; NaN for one value) and count over seeds."""
    mean: float
    std: float
    n: int


def mean_std_over_seeds(values):
    """Mean and sample standard deviation over independent runs (figure 6 error bars).

    Parameters
    ----------
    values : array_like, runs along axis 0 (at least one).

    Returns
    -------
    SeedStats
    """
    v = np.asarray(values, dtype=float)
    if v.ndim == 0 or v.shape[0] < 1:
        raise ValueError(f"values must hold at least one run along axis 0, got shape {v.shape}")
    n = v.shape[0]
    std = v.std(axis=0, ddof=1) if n > 1 else np.full(v.shape[1:], np.nan)
    mean = v.mean(axis=0)
    if v.ndim == 1:
        return SeedStats(float(mean), float(std), n)
    return SeedStats(mean, std, n)


class SeedInterval(NamedTuple):
    """Mean over independent seeds with its Student-t interval (:func:`interval_over_seeds`)."""
    mean: float
    std: float
    lo: float
    hi: float
    runs: int


def interval_over_seeds(values, confidence: float = 0.95, log: bool = False) -> SeedInterval:
    """Mean, sample std and the two-sided Student-t interval of the mean of ``values`` (one per seed,
    the seeds independent): ``mean +- t_{(1+confidence)/2, k-1} std / sqrt(k)``.  With ``log`` the
    interval is formed for ln(values) and mapped back (a positive quantity such as M: the mean is
    then the geometric mean).  One seed gives an infinite interval (no scatter to estimate)."""
    v = np.asarray(values, dtype=float).ravel()
    if v.size < 1 or not np.all(np.isfinite(v)):
        raise ValueError(f"values must be at least one finite number, got {values!r}")
    if not 0 < confidence < 1:
        raise ValueError(f"confidence must lie in (0, 1), got {confidence!r}")
    if log:
        if np.any(v <= 0):
            raise ValueError("values must be > 0 for a log interval")
        v = np.log(v)
    k = v.size
    mean = float(v.mean())
    std = float(v.std(ddof=1)) if k > 1 else float("nan")
    half = float(stats.t.ppf(0.5 + confidence / 2, k - 1) * std / math.sqrt(k)) if k > 1 else float("inf")
    lo, hi = mean - half, mean + half
    if log:
        return SeedInterval(math.exp(mean), std, math.exp(lo) if math.isfinite(lo) else 0.0,
                            math.exp(hi) if math.isfinite(hi) else float("inf"), k)
    return SeedInterval(mean, std, lo, hi, k)


class ResolutionFit(NamedTuple):
    """Extrapolation ``mu(R/a) = mu_inf + b (a/R)`` of :func:`fit_resolution`."""
    mu_inf: float
    mu_inf_err: float
    ci: tuple
    b: float
    b_err: float
    chi2_dof: float
    points: int
    confidence: float


def fit_resolution(r_over_a, mu, mu_err, confidence=0.95):
    """Fit the approach of a measured quantity to the continuum, ``mu = mu_inf + b (a/R)``.

    The resolution error of a disk of radius R drawn from particles of spacing a is taken as
    linear in ``a/R``: the disk's effective (hydrodynamic) radius is ``R + delta a`` with a
    fixed ``delta``, and mu_rel depends on c through the area ``pi (R + delta a)^2``, so to first
    order ``mu_rel(R/a) - mu_rel(inf)`` is proportional to ``a/R``.  Weighted least squares with
    weights ``1 / mu_err^2``; the covariance is scaled by ``chi2/dof`` when that exceeds 1 (the
    scatter about the line is then larger than the error bars say), and the interval uses the
    Student t quantile with ``points - 2`` dof (normal for two points, exact line).

    Parameters
    ----------
    r_over_a, mu, mu_err : array_like, at least 2 distinct R/a; mu_err > 0.

    Returns
    -------
    ResolutionFit
    """
    x = 1.0 / _series("r_over_a", r_over_a)
    y = _series("mu", mu)
    s = _series("mu_err", mu_err)
    if not (x.shape == y.shape == s.shape):
        raise ValueError(f"r_over_a, mu, mu_err must have one shape, got {x.shape}, {y.shape}, {s.shape}")
    _positive_array("r_over_a", 1.0 / x, x.shape)
    _positive_array("mu_err", s, x.shape)
    if np.unique(x).size < 2:
        raise ValueError("r_over_a must contain at least 2 distinct values")
    n = x.size
    X = np.stack([np.ones(n), x], axis=1)
    wts = 1.0 / s
    coef, *_ = np.linalg.lstsq(X * wts[:, None], y * wts, rcond=None)
    cov = np.linalg.inv((X * wts[:, None] ** 2).T @ X)
    dof = n - 2
    chi2 = float(np.sum(((y - X @ coef) * wts) ** 2))
    chi2_dof = chi2 / dof if dof > 0 else float("nan")
    if dof > 0 and chi2_dof > 1:
        cov = cov * chi2_dof
    q = stats.t.ppf(0.5 + confidence / 2, dof) if dof > 0 else stats.norm.ppf(0.5 + confidence / 2)
    se = float(np.sqrt(cov[0, 0]))
    mu_inf = float(coef[0])
    return ResolutionFit(mu_inf, se, (mu_inf - q * se, mu_inf + q * se), float(coef[1]),
                         float(np.sqrt(cov[1, 1])), chi2_dof, n, float(confidence))


def fit_cubic(rows, k_paper=28.5) -> dict:
    """Least-squares k of mu_s(c)/mu_s(0) = 1 + 2c + k c^3 (the form of eq. (34)) from summary rows
    of one (method, N, body force), at the placed concentrations.

    Generalised least squares with the full covariance of the mu_rel means: the points share the
    c = 0 reference, Cov_ij = r_i r_j s_0^2 + delta_ij r_i^2 s_i^2 with s the relative standard
    errors of the means.  Without seed scatter (one seed, or an exact method) the fit is unweighted
    and k_err comes from the residuals.  Returns k, k_err, chi2_dof, dof, points, weighted.
    """
    ref = [r for r in rows if r["concentration"] == 0.0]
    pts = [r for r in rows if r["concentration"] > 0 and np.isfinite(r["mu_rel"])]
    c = np.array([r["c_placed"] for r in pts])
    y = np.array([r["mu_rel"] for r in pts]) - 1 - 2 * c
    x = c ** 3
    out = {"points": len(pts), "dof": len(pts) - 1, "k_paper": k_paper}
    if not pts:
        return {**out, "k": float("nan"), "k_err": float("nan"), "chi2_dof": float("nan"), "weighted": False}
    sem = lambda r: r["mu_eff_std"] / math.sqrt(r["runs"]) / r["mu_eff"]  # noqa: E731
    s0 = sem(ref[0]) if ref and ref[0]["runs"] else float("nan")
    s = np.array([sem(r) for r in pts])
    r = np.array([p["mu_rel"] for p in pts])
    if np.isfinite(s0) and np.all(np.isfinite(s)) and np.all(s > 0):
        cov = s0 ** 2 * np.outer(r, r) + np.diag((r * s) ** 2)
        W = np.linalg.inv(cov)
        a = float(x @ W @ x)
        k = float(x @ W @ y) / a
        res = y - k * x
        chi2 = float(res @ W @ res)
        return {**out, "k": k, "k_err": 1 / math.sqrt(a), "weighted": True,
                "chi2_dof": chi2 / out["dof"] if out["dof"] > 0 else float("nan")}
    a = float(x @ x)
    k = float(x @ y) / a
    res = y - k * x
    var = float(res @ res) / out["dof"] if out["dof"] > 0 else float("nan")
    return {**out, "k": k, "k_err": math.sqrt(var / a), "chi2_dof": float("nan"), "weighted": False}
