"""Compiled twin of the SPH pair loops of :meth:`refsim_sph.force.SPHForce.add_forces` (numba, the
``fast`` extra): the density pass (17) with the Lucy kernel (18) and the force pass of (17), (19),
(20), as plain loops over the pairs.

The NumPy method is the specification; these loops do the same floating-point operations per pair
in the same order (the comments name the NumPy line each follows), and everything that is per
particle (the equation of state (19), the boundary values, the shear factors from their pair sums,
the power-law viscosity) stays in NumPy.  Chosen by ``kernel = "compiled"`` (:mod:`refsim.kernels`).

Deterministic accumulation: each loop is serial and adds pair ``k``'s terms to per-particle arrays
in pair order (``out[i_k] += w_k`` then ``out[j_k] += w_k``, or ``-=`` for the antisymmetric force
sum).  That is the order of the NumPy path's sparse incidence products
(:class:`refsim.forces.PairSums`, a column-by-column matrix-vector product), so both kernels give
the same bits; only the core energy (a diagnostic) is summed in another order, and the core term
(20) is taken on every fluid-fluid pair as ``max(1 - r^2/a_core^2, 0)^3`` where NumPy takes the pairs
inside ``a_core``: the two differ by ~1e-48 for a pair within round-off of ``a_core``.
"""
from __future__ import annotations

import math

import numba
import numpy as np


@numba.njit(cache=True)
def density_pass(i, j, r2, dx, dy, w, dwr, G, rho_sum, g_sum, inv_h, norm, dwr_scale, eps_a2, shear):
    """Pass 1 over the density pairs: the Lucy kernel (18) ``psi(r)`` into ``w``, ``psi'(r)/r`` into
    ``dwr`` and ``G = psi'(r) / (r (r^2 + eps a^2))`` of (19) into ``G``; the density sum (17)
    ``sum_j psi(r_ij)`` at both ends into ``rho_sum`` and, with ``shear``, the shear-factor summands
    ``x_ij^2 y_ij^2 G_ij`` into ``g_sum`` (both start at zero).

    With ``om = 1 - min(r/h, 1)``: ``psi = norm (4 - 3 om) om^3 = norm (1 + 3 r/h)(1 - r/h)^3`` and
    ``psi'/r = -12 norm om^2 / h^2`` (:func:`refsim_sph.kernel.lucy_with_gradient`)."""
    for k in range(len(i)):
        r = math.sqrt(r2[k])
        om = r * inv_h
        om = min(om, 1.0)             # np.minimum (a select, not a branch; NaN stays NaN)
        om = 1.0 - om
        om2 = om * om
        wk = om * 3.0
        wk = 4.0 - wk
        wk *= norm
        wk *= om2
        wk *= om                      # psi(r), eq. (18)
        dk = om2 * dwr_scale          # psi'(r) / r
        g = r2[k] + eps_a2
        g = dk / g                    # G of (19)
        w[k] = wk
        dwr[k] = dk
        G[k] = g
        rho_sum[i[k]] += wk           # (17), both ends
        rho_sum[j[k]] += wk
        if shear:
            t = dx[k] * dy[k]
            t *= t
            t *= g
            g_sum[i[k]] += t
            g_sum[j[k]] += t


@numba.njit(cache=True)
def force_pass(i, j, li, lj, dx, dy, G, dwr, r2, P, lam, q, use_lam, use_q, visc, mm,
               n_core, inv_core2, core_scale, f_sum):
    """Pass 2 over the force pairs: the pair force of (17), (19), (20) along ``r_ij``,

    ``coef = -m^2 [(p_i/rho_i^2 + p_j/rho_j^2) psi'/r + S_ij]``,
    ``S_ij = -16 nu (v_ij . r_ij) G_ij / ((rho_i + rho_j) lambda_ij)`` (``visc = -16 nu``; with the
    power law ``-16 (v_ij . r_ij) G / (rho_i rho_j (1/mu_i + 1/mu_j))``, ``visc = -16``), plus for the
    first ``n_core`` pairs (the fluid-fluid ones) closer than ``a_core`` the core force (20)
    ``(2 f / a_core)(1 - r^2/a_core^2)^3`` (``core_scale = 2 f / a_core``); ``coef r_ij`` added to
    ``i`` and subtracted from ``j`` (``f_sum``, shape (n, 2), starting at zero: x and y of a
    particle side by side, one cache line).  ``P`` holds per particle, side by side (one cache line
    read per end of a pair, not four), ``v_x, v_y, rho`` and ``p / rho^2``;
    ``li, lj`` are the shear-factor partners of a pair.  Returns ``sum (1 - r^2/a_core^2)^4`` over the
    core pairs (the energy of (20) over ``f a_core / 4``)."""
    e = 0.0
    for k in range(len(i)):
        a = i[k]
        b = j[k]
        # viscous part of (19)
        vr = (P[a, 0] - P[b, 0]) * dx[k]
        t = (P[a, 1] - P[b, 1]) * dy[k]
        vr += t
        if use_q:
            den = P[a, 2] * P[b, 2]
            den *= q[li[k]] + q[lj[k]]
        else:
            den = P[a, 2] + P[b, 2]
        if use_lam:
            lp = lam[li[k]] + lam[lj[k]]
            lp *= 0.5
            den *= lp
        vr *= G[k]
        vr /= den
        vr *= visc
        # pressure part (p_i / rho_i^2 + p_j / rho_j^2) psi'/r, eq. (17)
        coef = P[a, 3] + P[b, 3]
        coef *= dwr[k]
        coef += vr
        coef *= mm
        if k < n_core:
            # core potential (20) between fluid particles: zero from r = a_core on, where NumPy
            # leaves the pair out (max(.., 0): a select, not a branch mispredicted at random; at
            # r^2 within round-off of a_core^2 the term is ~1e-48 where NumPy has none)
            c = r2[k] * inv_core2
            c += 1.0
            c = max(c, 0.0)
            c3 = c * c
            c3 *= c
            e += c3 * c
            c3 *= core_scale
            coef += c3
        fx = dx[k] * coef
        fy = dy[k] * coef
        f_sum[a, 0] += fx             # Newton's third law by construction
        f_sum[b, 0] -= fx
        f_sum[a, 1] += fy
        f_sum[b, 1] -= fy
    return e


def warm_up() -> None:
    """Compile (or load from the cache) both passes on two particles."""
    i, j = np.zeros(1, np.intp), np.ones(1, np.intp)
    one, two = np.ones(1), np.ones(2)
    for shear in (True, False):
        density_pass(i, j, one, one, one, np.empty(1), np.empty(1), np.empty(1), np.zeros(2), np.zeros(2),
                     0.4, 1.0, -1.0, 0.0, shear)
    for flags in ((True, False), (False, True), (False, False)):
        force_pass(i, j, i, j, one, one, one, one, one, np.ones((2, 4)), two, two, flags[0], flags[1],
                   -16.0, -1.0, 1, -1.0, 2.0, np.zeros((2, 2)))
