"""Compiled twins of the spline pair force (14) and of the per-step pair geometry: plain loops,
compiled by numba (the ``fast`` extra).

:meth:`refsim.forces.SplineForce.add_forces` is the specification; :func:`spline_forces` does the
same per pair, in the same floating-point operations and order, and is chosen by
``kernel = "compiled"`` (:mod:`refsim.kernels`).  Importing this module imports numba.

Deterministic accumulation: one pass over the pairs in pair order (serial, no threads), the force
of pair ``k`` added to two per-particle sums ``A[i_k]`` and ``B[j_k]``, then ``f += A``,
``f -= B``: exactly what the NumPy path's ``f += np.bincount(i, w)``, ``f -= np.bincount(j, w)``
computes, so the two kernels give the same bits.  :func:`pair_geometry` and :func:`wrap_x` are the
twins of :meth:`refsim.pairs.Pairs.update` (no sums: each pair's separation is its own).
"""
from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True)
def spline_force_over_r(r2, a2, f_over_a, b2, inv_span, cut2, smooth):
    """``F(r) / r`` of eq. (14) from ``r^2`` (:meth:`refsim.forces.SplineForce.magnitude_over_r`):
    with ``u = a^2 / r^2``, ``(f / a) u^4 (u^3 - 1) k(r)`` where
    ``k = (1 - s^2)^2``, ``s = clip((r^2 - b^2) / (a_cut^2 - b^2), 0, 1)`` (``smooth``: a_cut > b),
    or the sharp cut ``k = [r^2 < a_cut^2]`` of the purely repulsive contact (a_cut <= b)."""
    u = a2 / r2
    u2 = u * u
    out = u2 * u                 # u^3
    out -= 1.0
    u2 *= u2                     # u^4
    out *= u2
    if smooth:
        s = r2 - b2
        s *= inv_span
        s = min(max(s, 0.0), 1.0)    # np.clip (a select, not a branch: a mispredicted branch per
        s *= s                       # pair would double the loop's time; NaN stays NaN as in NumPy)
        s = 1.0 - s
        s *= s                   # k(r) of (14)
        s *= f_over_a
        out *= s
    else:
        out *= f_over_a * (1.0 if r2 < cut2 else 0.0)
    return out


@numba.njit(cache=True)
def spline_forces(i, j, dx, dy, r2, f, a2, f_over_a, b2, inv_span, cut2, smooth):
    """Eq. (14) on the pairs ``(i_k, j_k)``: ``F_ij = (F(r)/r) r_ij`` added to ``f[i]`` and subtracted
    from ``f[j]`` (Newton's third law by construction), summed in pair order (module docstring)."""
    n = f.shape[0]
    acc = np.zeros((n, 4))       # per particle: sum over i of F_x, F_y, then over j (one cache line)
    for k in range(len(i)):
        fm = spline_force_over_r(r2[k], a2, f_over_a, b2, inv_span, cut2, smooth)
        fx = dx[k] * fm
        fy = dy[k] * fm
        a = i[k]
        b = j[k]
        acc[a, 0] += fx
        acc[a, 1] += fy
        acc[b, 2] += fx
        acc[b, 3] += fy
    for p in range(n):
        f[p, 0] += acc[p, 0]
        f[p, 0] -= acc[p, 2]
        f[p, 1] += acc[p, 1]
        f[p, 1] -= acc[p, 3]


@numba.njit(cache=True)
def pair_geometry(x, i, j, dx, dy, r2, lx, inv_lx, image_x, ly, inv_ly, image_y):
    """Separations ``x_i - x_j`` of every pair and ``r^2`` (:meth:`refsim.pairs.Pairs.update`):
    ``dx = x_i - x_j``, with the minimum image ``d - rint(d / L) L`` in x when ``image_x`` (every
    pair may straddle the edge) and in y when ``image_y`` (periodic y); ``r^2 = dx^2 + dy^2``."""
    for k in range(len(i)):
        a = i[k]
        b = j[k]
        d = x[a, 0] - x[b, 0]
        if image_x:
            t = d * inv_lx
            t = np.rint(t)
            t *= lx
            d -= t
        e = x[a, 1] - x[b, 1]
        if image_y:
            t = e * inv_ly
            t = np.rint(t)
            t *= ly
            e -= t
        dx[k] = d
        dy[k] = e
        q = d * d
        q += e * e
        r2[k] = q


@numba.njit(cache=True)
def wrap_x(idx, start, stop, dx, dy, r2, lx, inv_lx):
    """The minimum image in x of the pairs that may straddle the periodic edge (``Pairs.wrap_x``:
    the pairs ``idx``, or ``start .. stop - 1`` when ``idx`` is empty), and their ``r^2`` again."""
    n = len(idx) if len(idx) else stop - start
    for m in range(n):
        k = idx[m] if len(idx) else start + m
        d = dx[k]
        t = d * inv_lx
        t = np.rint(t)
        t *= lx
        d -= t
        dx[k] = d
        e = dy[k]
        q = d * d
        q += e * e
        r2[k] = q


@numba.njit(cache=True)
def group_pairs(i, j, code, body, lookup, drop, both_body):
    """The pairs grouped by kind category (:func:`refsim.pairs._group_pairs`): pair ``k``'s rank is
    ``lookup[code[i] << 5 | code[j]]``, ``drop`` when both ends are fixed or (flag ``both_body``) members
    of one body; a stable counting sort by rank, the dropped pairs left out.  Returns ``i, j`` grouped
    and the start of each rank (``drop + 1`` offsets)."""
    m = len(i)
    rank = np.empty(m, np.uint8)
    count = np.zeros(drop + 1, np.intp)
    for k in range(m):
        a = i[k]
        b = j[k]
        r = lookup[(code[a] << 5) | code[b]]
        if r & both_body:
            r &= both_body - 1
            if body[a] == body[b]:
                r = drop
        rank[k] = r
        count[r] += 1
    starts = np.zeros(drop + 1, np.intp)
    for r in range(drop):
        starts[r + 1] = starts[r] + count[r]
    fill = starts[:drop].copy()
    n_kept = starts[drop]
    i_out = np.empty(n_kept, np.intp)
    j_out = np.empty(n_kept, np.intp)
    for k in range(m):
        r = rank[k]
        if r < drop:
            q = fill[r]
            i_out[q] = i[k]
            j_out[q] = j[k]
            fill[r] = q + 1
    return i_out, j_out, starts


def warm_up() -> None:
    """Compile (or load from the cache) both variants of :func:`spline_forces` and the pair
    geometry on two particles."""
    i, j = np.zeros(1, np.intp), np.ones(1, np.intp)
    d = np.ones(1)
    for smooth in (True, False):
        spline_forces(i, j, d, d, d, np.zeros((2, 2)), 1.0, 1.0, 1.0, 1.0, 4.0, smooth)
    x = np.zeros((2, 2))
    for image in (True, False):
        pair_geometry(x, i, j, d.copy(), d.copy(), d.copy(), 1.0, 1.0, image, 1.0, 1.0, image)
    wrap_x(np.zeros(0, np.intp), 0, 1, d.copy(), d.copy(), d.copy(), 1.0, 1.0)
    wrap_x(i, 0, 0, d.copy(), d.copy(), d.copy(), 1.0, 1.0)
    group_pairs(i, j, np.zeros(2, np.intp), np.full(2, -1, np.intp), np.zeros(1024, np.uint8), 7, 8)
