"""Closed forms of the paper: channel flow (section 2) and parameter scaling (section 3.3).

Every function is pure and accepts scalars or NumPy arrays (broadcast together).
Equation numbers (1)-(34) are those of the paper.  Coordinates: x along the flow,
y across the channel, measured from the centre line, walls (no-slip planes) at
y = +-w/2.  ``f_p`` is the driving force per unit volume, f_p = j_p + rho f_x (3);
with a body force g (per unit mass) only, f_p = rho g.
"""
from __future__ import annotations

import numpy as np

__all__ = [
    "poiseuille_profile", "v_max", "v_average", "generalized_consistency",
    "power_law_intercept", "consistency_from_fit", "effective_viscosity",
    "einstein", "fit34", "suspension_density", "reynolds", "startup_profile",
    "scale_pd", "scale_sph", "pd_viscosity_scale", "sound_speed", "t_star", "t_star_at", "wall_shear_rate",
    "peclet",
]


def _positive(name, value):
    """Return ``value`` as a float array; raise ValueError unless every entry is > 0."""
    arr = np.asarray(value, dtype=float)
    bad = ~(arr > 0)  # also catches NaN
    if np.any(bad):
        raise ValueError(f"{name} must be > 0 (allowed range (0, inf)), got {arr[bad].flat[0]!r}")
    return arr


def _in_range(name, value, lo, hi):
    arr = np.asarray(value, dtype=float)
    bad = ~((arr >= lo) & (arr <= hi))
    if np.any(bad):
        raise ValueError(f"{name} must lie in [{lo}, {hi}], got {arr[bad].flat[0]!r}")
    return arr


def _out(x):
    """Return a Python float for 0-d results, the array otherwise."""
    return float(x) if np.ndim(x) == 0 else x


# --------------------------------------------------------------------------- section 2
def v_max(f_p, w, M, n=1.0):
    """Centre-line velocity of power-law channel flow, eq. (9).

    v_m = n/(n+1) * (w/2) * (f_p w / (2 M))**(1/n)

    Parameters
    ----------
    f_p : float or array, driving force per unit volume (> 0).
    w : float or array, channel width (> 0).
    M : float or array, consistency index of (8) (> 0); M = mu for n = 1.
    n : float or array, behaviour index of (8) (> 0).
    """
    f_p, w, M, n = (_positive(k, v) for k, v in
                    (("f_p", f_p), ("w", w), ("M", M), ("n", n)))
    return _out(n / (n + 1) * (w / 2) * (f_p * w / (2 * M)) ** (1 / n))


def v_average(f_p, w, M, n=1.0):
    """Cross-section average velocity, eq. (10).

    v_av = n/(2n+1) * (w/2) * (f_p w / (2 M))**(1/n),  so v_av / v_m = (n+1)/(2n+1).
    Arguments as in :func:`v_max`.
    """
    f_p, w, M, n = (_positive(k, v) for k, v in
                    (("f_p", f_p), ("w", w), ("M", M), ("n", n)))
    return _out(n / (2 * n + 1) * (w / 2) * (f_p * w / (2 * M)) ** (1 / n))


def poiseuille_profile(y, w, f_p, M, n=1.0):
    """Steady velocity profile of a power-law fluid in a channel, eq. (9).

    v(y) = v_m [1 - |2y/w|**((n+1)/n)],  |y| <= w/2,

    the profile being symmetric about the centre line (the shear rate in (6) is the
    odd extension sign(tau) |tau/M|**(1/n) of the inverse of (8)).

    Parameters
    ----------
    y : float or array, distance from the centre line, |y| <= w/2.
    w, f_p, M, n : as in :func:`v_max`.

    Raises
    ------
    ValueError
        if n <= 0, w <= 0, M <= 0, f_p <= 0 or |y| > w/2.
    """
    w_arr = _positive("w", w)
    y = np.asarray(y, dtype=float)
    bad = ~(np.abs(y) <= w_arr / 2 * (1 + 1e-12))
    if np.any(bad):
        raise ValueError(f"y must satisfy |y| <= w/2 = {np.max(w_arr) / 2!r}, "
                         f"got {np.broadcast_to(y, bad.shape)[bad].flat[0]!r}")
    n_arr = _positive("n", n)
    eta = np.minimum(np.abs(2 * y / w_arr), 1.0)
    return _out(v_max(f_p, w, M, n) * (1 - eta ** ((n_arr + 1) / n_arr)))


def generalized_consistency(M, n, w):
    """Generalised consistency factor M_p of eq. (11): f_p = M_p v_av**n.

    M_p = M (2 + 1/n)**n / (w/2)**(n+1).  With w = 2 (half-width units),
    M_p = 3 mu for n = 1 and M_p -> M = tau_0 for n -> 0.
    """
    M, n, w = _positive("M", M), _positive("n", n), _positive("w", w)
    return _out(M * (2 + 1 / n) ** n / (w / 2) ** (n + 1))


def power_law_intercept(M, n, w):
    """Intercept C of the log-log law (13): ln v_av = C + A ln f_p, A = 1/n.

    C = -ln(2 + A) + (1 + A) ln(w/2) - A ln M.
    """
    M, n, w = _positive("M", M), _positive("n", n), _positive("w", w)
    A = 1 / n
    return _out(-np.log(2 + A) + (1 + A) * np.log(w / 2) - A * np.log(M))


def consistency_from_fit(A, C, w):
    """Invert (13): slope A and intercept C of ln v_av vs ln f_p -> (n, M).

    n = 1/A,  ln M = [(1 + A) ln(w/2) - ln(2 + A) - C] / A.

    Returns
    -------
    n, M : float or array
    """
    A, w = _positive("A", A), _positive("w", w)
    C = np.asarray(C, dtype=float)
    lnM = ((1 + A) * np.log(w / 2) - np.log(2 + A) - C) / A
    return _out(1 / A), _out(np.exp(lnM))


def effective_viscosity(f_p, w, v_av):
    """Effective (Newtonian) viscosity of the suspension, eq. (12): mu_s = f_p w^2 / (12 v_av)."""
    f_p, w, v_av = _positive("f_p", f_p), _positive("w", w), _positive("v_av", v_av)
    return _out(f_p * w ** 2 / (12 * v_av))


def einstein(c, dim=2):
    """Einstein relative viscosity mu_s(c)/mu_s(0) = 1 + beta c, eq. (1).

    beta = 2 in 2D, 5/2 in 3D.  c is the area (2D) or volume (3D) fraction, 0 <= c <= 1.
    """
    beta = {2: 2.0, 3: 2.5}.get(dim)
    if beta is None:
        raise ValueError(f"dim must be 2 or 3, got {dim!r}")
    return _out(1 + beta * _in_range("c", c, 0.0, 1.0))


def relative_viscosity(c, model: str = "fit34"):
    """mu_s(c) / mu_s(0) by the 2D Einstein line (1) (``"einstein"``) or the fit (34) (``"fit34"``)."""
    if model == "einstein":
        return einstein(c, dim=2)
    if model == "fit34":
        return fit34(c)
    raise ValueError(f"viscosity model must be 'fit34' or 'einstein', got {model!r}")


def start_relative_viscosity(scene, c) -> float:
    """The mu_s / mu_f of the ``suspension`` start profile: ``scene.start_mu_rel`` when given (e.g. the
    value measured at a coarser R/a), else the scene's ``viscosity_model`` at c; 1 at c = 0, where the
    suspension is the carrier (so a sweep's added c = 0 reference starts from the exact profile)."""
    if c == 0:
        return 1.0
    if getattr(scene, "start_mu_rel", None) is not None:
        return float(scene.start_mu_rel)
    return float(relative_viscosity(c, scene.viscosity_model))


def wall_matched_consistency(mu0, f_p, w, n):
    """The consistency M of (8) whose wall viscosity equals ``mu0`` at driving force ``f_p``.

    The wall stress of channel flow is ``tau_w = f_p w / 2`` for every rheology (6), so with
    ``gamma_N = tau_w / mu0`` (the Newtonian wall shear rate) ``M = mu0 gamma_N^(1 - n)`` gives
    ``M gamma_w^(n - 1) = mu0`` at the wall: Reynolds and Mach numbers stay the Newtonian ones."""
    mu0, f_p, w, n = (_positive(k, v) for k, v in (("mu0", mu0), ("f_p", f_p), ("w", w), ("n", n)))
    return _out(mu0 * (0.5 * f_p * w / mu0) ** (1.0 - n))


def fit34(c, k=28.5):
    """The paper's fit of the relative viscosity, eq. (34): 1 + 2c + k c^3 (k = 28.5), 0 <= c <= 1."""
    c = _in_range("c", c, 0.0, 1.0)
    return _out(1 + 2 * c + k * c ** 3)


def suspension_density(m, n_fluid, m_p, n_proppant, w):
    """Mean (areal) density of the suspension in a w x w box, eq. (33).

    rho_s = (m N_f + m_p N_p) / w^2.
    """
    m, m_p, w = _positive("m", m), _positive("m_p", m_p), _positive("w", w)
    n_f = _in_range("n_fluid", n_fluid, 0, np.inf)
    n_p = _in_range("n_proppant", n_proppant, 0, np.inf)
    return _out((m * n_f + m_p * n_p) / w ** 2)


def reynolds(rho, g, w, mu):
    """Reynolds number of body-force-driven Poiseuille flow, eq. (27).

    Re = rho v_max w / mu = rho^2 g w^3 / (8 mu^2), v_max from (9) with n = 1, f_p = rho g.
    """
    rho, g, w, mu = (_positive(k, v) for k, v in
                     (("rho", rho), ("g", g), ("w", w), ("mu", mu)))
    return _out(rho ** 2 * g * w ** 3 / (8 * mu ** 2))


def startup_profile(y, t, w, g, nu, n_terms=200):
    """Plane Poiseuille flow started from rest (classical Fourier series).

    Solves u_t = nu u_yy + g on |y| < w/2 with u(+-w/2, t) = 0 and u(y, 0) = 0:

    u(y, t) = g/(2 nu) (w^2/4 - y^2)
              - 4 g w^2 / (nu pi^3) sum_{k>=0} (-1)^k / (2k+1)^3 cos(l_k y) exp(-nu l_k^2 t),

    l_k = (2k+1) pi / w.  As t -> inf it tends to (9) with n = 1, f_p/M = g/nu.
    The steady part is exact; truncating the series leaves an error < ~ g w^2 / (nu n_terms^3)
    at t = 0 and decaying like exp(-nu l_N^2 t) afterwards.

    Parameters
    ----------
    y : float or array, distance from the centre line, |y| <= w/2.
    t : float or array (broadcast with y), time since start, t >= 0.
    w : float, channel width (> 0).
    g : float, body force per unit mass (> 0).
    nu : float, kinematic viscosity (> 0).
    n_terms : int, number of series terms (>= 1).
    """
    w, g, nu = _positive("w", w), _positive("g", g), _positive("nu", nu)
    if int(n_terms) != n_terms or n_terms < 1:
        raise ValueError(f"n_terms must be an integer >= 1, got {n_terms!r}")
    t = _in_range("t", t, 0.0, np.inf)
    y = np.asarray(y, dtype=float)
    if np.any(np.abs(y) > w / 2 * (1 + 1e-12)):
        raise ValueError(f"y must satisfy |y| <= w/2 = {float(w) / 2!r}, got max |y| = {np.max(np.abs(y))!r}")
    y, t = np.broadcast_arrays(y, t)
    k = np.arange(int(n_terms))
    lam = (2 * k + 1) * np.pi / w
    coef = 4 * g * w ** 2 / (nu * np.pi ** 3) * (-1.0) ** k / (2 * k + 1) ** 3
    series = np.sum(coef * np.cos(lam * y[..., None]) * np.exp(-nu * lam ** 2 * t[..., None]), axis=-1)
    return _out(g / (2 * nu) * (w ** 2 / 4 - y ** 2) - series)


# --------------------------------------------------------------------------- section 3.3
def _ratio(n0, n1):
    return _positive("n0", n0) / _positive("n1", n1)


def scale_pd(a, m, f, g, n0, n1):
    """Particle-dynamics parameters for N1 particles from those for N0, eqs. (21), (22), (28).

    a1 = sqrt(N0/N1) a0,  m1 = (N0/N1) m0,  f1 = sqrt(N0/N1) f0,  g1 = (N0/N1) g0.

    Keeps the box size sqrt(N) a, density m/a^2, sound speed sqrt(6 f a/m) and, since the
    emergent viscosity scales by (25), the Reynolds number (27).  The time step should follow
    t* of (26), which scales as sqrt(N0/N1).

    Returns
    -------
    dict with keys "a", "m", "f", "g".
    """
    r = _ratio(n0, n1)
    a, m, f, g = (_positive(k, v) for k, v in (("a", a), ("m", m), ("f", f), ("g", g)))
    return {"a": _out(np.sqrt(r) * a), "m": _out(r * m), "f": _out(np.sqrt(r) * f), "g": _out(r * g)}


def scale_sph(a, m, n0, n1):
    """SPH parameters for N1 particles from those for N0 (end of section 3.3).

    Spacing (and smoothing length, which is proportional to it) and mass scale as in (21), (22);
    the kinematic viscosity nu and the body force g are model inputs and are kept.

    Returns
    -------
    dict with keys "a", "m".
    """
    r = _ratio(n0, n1)
    a, m = _positive("a", a), _positive("m", m)
    return {"a": _out(np.sqrt(r) * a), "m": _out(r * m)}


def pd_viscosity_scale(n0, n1):
    """Ratio mu1/mu0 of the emergent PD viscosities, eq. (25): sqrt(N0/N1)."""
    return _out(np.sqrt(_ratio(n0, n1)))


def sound_speed(f, a, m):
    """Sound speed of the spline/LJ-type fluid, v_s = sqrt(6 f a / m) (section 3.3)."""
    f, a, m = _positive("f", f), _positive("a", a), _positive("m", m)
    return _out(np.sqrt(6 * f * a / m))


def wall_shear_rate(f_p, w, mu):
    """Wall shear rate of Newtonian channel flow, gamma_w = tau_w / mu = f_p w / (2 mu) (the wall
    stress tau_w = f_p w / 2 of (6) holds for any rheology; mu the effective viscosity (12))."""
    f_p, w, mu = _positive("f_p", f_p), _positive("w", w), _positive("mu", mu)
    return _out(f_p * w / (2 * mu))


def peclet(gamma_dot, R, mu, kT):
    """Rotational Peclet number of a disk of radius R in a 2D fluid of viscosity mu sheared at
    gamma_dot: Pe = gamma_dot / D_r = 4 pi mu R^2 gamma_dot / kT (the rotational friction of a
    disk in a 2D fluid is 4 pi mu R^2 per unit depth).  Pe >> 1: the shear orders the disks faster
    than Brownian rotation randomises them (shear-thinning is possible); kT = 0 (an athermal
    method such as SPH) gives Pe = inf."""
    gamma_dot, R, mu = _positive("gamma_dot", gamma_dot), _positive("R", R), _positive("mu", mu)
    kT = np.asarray(kT, dtype=float)
    if np.any(~(kT >= 0)):
        raise ValueError(f"kT must be >= 0, got {kT!r}")
    with np.errstate(divide="ignore"):
        return _out(np.where(kT > 0, 4 * np.pi * mu * R ** 2 * gamma_dot / np.where(kT > 0, kT, 1.0), np.inf))


def t_star(m, a, f):
    """Period of small oscillations of one pair bond, eq. (26): t* = 2 pi sqrt(m a / (6 f))."""
    m, a, f = _positive("m", m), _positive("a", a), _positive("f", f)
    return _out(2 * np.pi * np.sqrt(m * a / (6 * f)))


def t_star_at(n_particles: int) -> float:
    """t* of (26) at N lattice sites with the m, a, f of (30) scaled by (21)-(22): 0.7695 sqrt(4e4 / N)
    (the unit of a scene's ``dt_factor``)."""
    p = scale_pd(0.3, 0.09, 0.3, 1.0, 40_000, n_particles)
    return float(t_star(p["m"], p["a"], p["f"]))

