"""Pair forces shared by more than one method, and the pair-accumulation primitive.

The spline force (14) lives in the core rather than in the ``pd`` plugin because
the SPH method uses it too, for proppant-fluid and proppant-proppant contacts
(section 3.2).
"""
from __future__ import annotations

import numpy as np

from .interfaces import ForceModel
from .theory import t_star
from .state import FLUID, PROPPANT, WALL


#: pairs per block of the pair arithmetic.  A force pass keeps about a dozen block-sized float64
#: temporaries live; at 32768 pairs they take 256 kB each, 3 MB together: an L2 of 2 MB (the machine
#: of issue 18) holds most of them and the rest are L3 hits.  The choice does not hinge on the cache
#: size: the step is within 5-10 % over a 4x range of blocks (same run, A B A B, one core, N = 4e4,
#: c = 0.15, 5 rounds, per-round median of the ratio to the reference step: SPH 0.91 at 32768 and
#: 0.83 at 8192, PD 1.00 and 0.97; an earlier run had 131072 at SPH 0.74, PD 0.79 against 0.83, 0.85
#: at 32768), and it rises for whole arrays (the temporaries then stream through memory).  So 32768
#: is safe on an L2 4x smaller, where 8192 would be the cache-sized block, at a cost of < 10 %.
#: At N <= 3e3 every pass is one block.
CHUNK = 32768


def chunks(m: int):
    """Slices covering ``range(m)`` in blocks of :data:`CHUNK` (at least one, possibly empty)."""
    return [slice(k, min(k + CHUNK, m)) for k in range(0, m, CHUNK)] or [slice(0, 0)]


def accumulate(f: np.ndarray, i: np.ndarray, j: np.ndarray, fij: np.ndarray) -> None:
    """Add pair forces ``fij`` (force on ``i`` due to ``j``) to ``f[i]`` and subtract from ``f[j]``.

    Uses ``np.bincount`` with weights (much faster than ``np.add.at``); exact Newton's
    third law by construction.
    """
    for d in range(f.shape[1]):
        accumulate_component(f[:, d], i, j, fij[:, d])


def accumulate_component(fd: np.ndarray, i: np.ndarray, j: np.ndarray, w: np.ndarray) -> None:
    """One component of :func:`accumulate`: ``fd[i] += w``, ``fd[j] -= w``."""
    n = len(fd)
    fd += np.bincount(i, w, n)
    fd -= np.bincount(j, w, n)


class PairSums:
    """Sums of pair quantities onto the particles, as products with the pair-particle incidence matrix.

    For pairs ``(i_k, j_k)`` of ``n`` particles, the sparse ``n x M`` matrices ``S`` (entries +1 at
    ``(i_k, k)`` and ``(j_k, k)``) and ``D`` (+1 at ``(i_k, k)``, -1 at ``(j_k, k)``) turn the
    accumulations of every pair method into one product each:

    * :meth:`both`: ``out_p = sum_{k: p in pair k} w_k``, e.g. the density sum (17),
      ``rho_i = m psi(0) + sum_j m psi(r_ij)``, or the shear factors;
    * :meth:`antisym`: ``out_p = sum_{k: i_k = p} w_k - sum_{k: j_k = p} w_k``, the pair force
      ``F_ij`` added to ``i`` and subtracted from ``j`` (Newton's third law by construction).

    One product is a single pass over the pairs where :func:`accumulate_component` needs one
    ``np.bincount`` per end (each of which also scans its indices for their range): about half
    the time (measured at N = 4e4, 3.5e5 pairs: 0.57 ms against 1.0-1.2 ms per component).
    ``w`` may also be ``(M, k)`` (``k`` columns in one pass), but writing such a block column by
    column is strided, so the force models pass contiguous ``(M,)`` columns.  The matrices are stored column-compressed: column ``k``
    holds just ``i_k, j_k``, so building them is two strided copies (no sort), once per neighbour
    list build.  Sums are in a different order from ``bincount``'s: equal to round-off.
    """

    def __init__(self, i: np.ndarray, j: np.ndarray, n: int):
        from scipy.sparse import csc_array
        m = len(i)
        itype = np.int32 if max(n, 2 * m + 1) < 2 ** 31 else np.int64
        idx = np.empty(2 * m, itype)
        idx[0::2] = i
        idx[1::2] = j
        ptr = np.arange(0, 2 * m + 1, 2, dtype=itype)
        ones = np.ones(2 * m)
        signs = ones.copy()
        signs[1::2] = -1.0
        self.n, self.m = int(n), m
        self._both = csc_array((ones, idx, ptr), shape=(n, m))
        self._anti = csc_array((signs, idx, ptr), shape=(n, m))

    def both(self, w: np.ndarray) -> np.ndarray:
        """``w`` of every pair added at both of its ends: shape ``(n,)`` or ``(n, k)``."""
        return self._both @ w

    def antisym(self, w: np.ndarray) -> np.ndarray:
        """``w`` of every pair added at ``i`` and subtracted at ``j``: shape ``(n,)`` or ``(n, k)``."""
        return self._anti @ w


def pair_sums(pairs, sel, n: int) -> PairSums:
    """The :class:`PairSums` of the pairs ``sel`` of ``pairs``, cached on the pair list (valid until
    the next neighbour-list build, which makes a new :class:`refsim.pairs.Pairs`)."""
    cache = pairs.__dict__.setdefault("_sums", {})
    key = ("slice", sel.start, sel.stop, sel.step, n) if isinstance(sel, slice) else ("index", id(sel), n)
    hit = cache.get(key)
    if hit is None or hit[0] is not sel and not isinstance(sel, slice):
        hit = (sel, PairSums(pairs.i[sel], pairs.j[sel], n))
        cache[key] = hit
    return hit[1]


class SplineForce(ForceModel):
    """The spline pair force of eq. (14) (Krivtsov's LJ-type spline potential).

    ``F_ij = f k(r) [(a/r)^13 - (a/r)^7] e_ij`` with ``e_ij = r_ij / r`` and

    ``k(r) = 1`` for ``r <= b``, ``(1 - ((r^2 - b^2)/(a_cut^2 - b^2))^2)^2`` for ``b < r < a_cut``,
    ``0`` beyond, where ``b = (13/7)^(1/6) a`` is the inflection point of the LJ potential
    (the point of strongest attraction), so the force and its slope go smoothly to zero.

    The paper prints the prefactor as ``f/a`` times the vector ``r_ij``; with the vector
    that would shift the strongest attraction to ``2^(1/6) a`` and make ``b`` not special.
    We read ``r_ij`` as the unit vector scaled by ``a``: the force magnitude at the
    well is ``f [(a/r)^13 - (a/r)^7]``, the LJ well depth is ``D = f a / 12``, the bond
    stiffness is ``6 f / a`` and the sound speed ``sqrt(6 f a / m)`` as in section 3.3.

    Parameters
    ----------
    a : float
        Equilibrium distance.
    f : float
        Force constant.
    cutoff : float
        a_cut (2.1 a for PD).  ``cutoff <= b`` gives a force truncated sharply at
        ``cutoff`` (with ``cutoff = a``: the purely repulsive proppant-proppant contact).
    kinds : tuple of kind pairs
    """

    name = "spline"
    #: has a compiled twin of :meth:`add_forces` (:func:`refsim.compiled.spline_forces`), chosen by
    #: the instance attribute ``kernel`` (:mod:`refsim.kernels`); the choice is not run state
    compiled_kernel = True
    checkpoint_transient = ("kernel",)
    #: the force's parameters come from the scene: a checkpoint may not change them
    checkpoint_derived = ("a", "f", "cutoff", "b", "kinds")

    def __init__(self, a: float, f: float, cutoff: float,
                 kinds=((FLUID, FLUID), (FLUID, WALL), (FLUID, PROPPANT), (PROPPANT, WALL))):
        if not (a > 0 and f > 0 and cutoff > 0):
            raise ValueError(f"spline force needs a, f, cutoff > 0, got {a}, {f}, {cutoff}")
        self.a, self.f, self.cutoff = float(a), float(f), float(cutoff)
        self.b = (13.0 / 7.0) ** (1.0 / 6.0) * self.a
        self.kinds = tuple(kinds)
        self.typical_spacing = self.a          # for the verification kit
        self.typical_dt = 0.01 * t_star(1.0, self.a, self.f)  # 0.01 t* (26) at unit mass
        #: return the potential energy from add_forces (costly; for diagnostics and tests)
        self.compute_energy = False

    @classmethod
    def example(cls):
        return cls(a=1.0, f=1.0, cutoff=2.1, kinds=((FLUID, FLUID), (FLUID, PROPPANT), (PROPPANT, PROPPANT)))

    def magnitude(self, r: np.ndarray) -> np.ndarray:
        """Signed force magnitude along ``e_ij`` (positive = repulsive), branch free."""
        r = np.asarray(r, float)
        return self.magnitude_over_r(r * r) * r

    def magnitude_over_r(self, r2: np.ndarray) -> np.ndarray:
        """``F(r) / r`` of eq. (14) from ``r^2`` alone (no square root, one division): with
        ``u = a^2 / r^2``, ``f [(a/r)^13 - (a/r)^7] / r = (f / a) u^4 (u^3 - 1)``, times ``k(r)``
        written in ``r^2``.  Exactly zero at and beyond the cut-off."""
        u = np.divide(self.a * self.a, r2)
        u2 = u * u
        out = u2 * u                       # u^3
        out -= 1.0
        u2 *= u2                           # u^4
        out *= u2
        if self.cutoff > self.b:
            s = np.subtract(r2, self.b * self.b, out=u)
            s *= 1.0 / (self.cutoff ** 2 - self.b ** 2)
            np.clip(s, 0.0, 1.0, out=s)
            s *= s
            np.subtract(1.0, s, out=s)
            s *= s
            s *= self.f / self.a
            out *= s
        else:
            out *= (self.f / self.a) * (r2 < self.cutoff * self.cutoff)
        return out

    def potential(self, r: np.ndarray) -> np.ndarray:
        """Pair potential: integral of the force from ``r`` to the cut-off (numerical, for
        energy diagnostics).  Gauss-Legendre on [r, cutoff], exact to ~1e-12 of f a."""
        r = np.asarray(r, float)
        xg, wg = np.polynomial.legendre.leggauss(24)
        rc = np.maximum(r, 0)
        lo = np.minimum(rc, self.cutoff)
        out = np.zeros_like(lo)
        # split at b to integrate the smooth pieces separately
        for lo_, hi_ in ((lo, np.maximum(lo, np.minimum(self.b, self.cutoff))),
                         (np.maximum(lo, np.minimum(self.b, self.cutoff)), np.full_like(lo, self.cutoff))):
            half = 0.5 * (hi_ - lo_)
            mid = 0.5 * (hi_ + lo_)
            pts = mid[..., None] + half[..., None] * xg
            out += half * (self.magnitude(np.maximum(pts, 1e-12)) * wg).sum(-1)
        return out

    def local_rates(self, state, pairs, sel):
        """Stiffness of each free particle along x and y (:meth:`ForceModel.local_rates`).

        For a pair, ``-d(F e_ij)/dx_i = -F'(r) e e^T - (F / r)(1 - e e^T)``; its diagonal entries are
        summed over the partners and divided by the particle's mass.  Near ``r = a`` the radial part
        is the bond stiffness ``6 f / a``; it grows as ``13 f a^13 / r^14`` inside, which is what a
        fluid particle pressed against proppant members feels.  No damping share."""
        r2 = pairs.r2[sel]
        n = state.n
        omega2 = np.zeros((n, 2))
        inside = np.nonzero(r2 < self.cutoff * self.cutoff * (1.0 - 1e-4))[0]
        if not len(inside):
            return None, omega2
        s = r2[inside]
        g = self.magnitude_over_r(s)                                  # F / r
        dlt = 1e-6
        dg = (self.magnitude_over_r(s * (1 + dlt)) - self.magnitude_over_r(s * (1 - dlt))) / (2 * dlt * s)
        fprime = g + 2.0 * s * dg                                     # dF/dr
        i, j = pairs.i[sel][inside], pairs.j[sel][inside]
        free = state.free.astype(float)
        wi, wj = free[i] / state.m[i], free[j] / state.m[j]
        for d, comp in enumerate((pairs.dx[sel][inside], pairs.dy[sel][inside])):
            e2 = comp * comp / s
            k = -fprime * e2 - g * (1.0 - e2)
            omega2[:, d] = np.bincount(i, k * wi, n) + np.bincount(j, k * wj, n)
        return None, omega2

    def add_forces(self, state, pairs, sel) -> float:
        """Eq. (14) on the pairs ``sel``: ``F_ij = (F(r)/r) r_ij`` per cache-sized block
        (:data:`CHUNK`), summed onto the particles with ``np.bincount``
        (:func:`accumulate_component`).  :func:`spline_forces_plain` is the readable reference,
        tested equal.  (An incidence product, :class:`PairSums`, is faster but sums in another
        order; the PD trajectories, chaotic, then differ from round-off on, and the slow statistical
        test of mu_rel(0.1) drew a seed pair outside its bound, so PD keeps the bincount order.)"""
        r2, dx, dy = pairs.r2[sel], pairs.dx[sel], pairs.dy[sel]
        if getattr(self, "kernel", None) == "compiled":
            return self._add_forces_compiled(state, pairs, sel, r2, dx, dy)
        fx, fy = np.empty(len(r2)), np.empty(len(r2))
        for s in chunks(len(r2)):          # cache-sized blocks (see CHUNK)
            fm = self.magnitude_over_r(r2[s])
            np.multiply(dx[s], fm, out=fx[s])
            np.multiply(dy[s], fm, out=fy[s])
        i, j = pairs.i[sel], pairs.j[sel]
        accumulate_component(state.f[:, 0], i, j, fx)
        accumulate_component(state.f[:, 1], i, j, fy)
        return float(self.potential(pairs.r[sel]).sum()) if self.compute_energy else 0.0

    def _add_forces_compiled(self, state, pairs, sel, r2, dx, dy) -> float:
        """:meth:`add_forces` by the compiled twin :func:`refsim.compiled.spline_forces` (same
        operations per pair, same summation order: the same bits)."""
        from .compiled import spline_forces
        c = np.ascontiguousarray
        smooth = self.cutoff > self.b
        spline_forces(c(pairs.i[sel]), c(pairs.j[sel]), c(dx), c(dy), c(r2), state.f, self.a * self.a,
                      self.f / self.a, self.b * self.b,
                      1.0 / (self.cutoff ** 2 - self.b ** 2) if smooth else 0.0,
                      self.cutoff * self.cutoff, smooth)
        return float(self.potential(pairs.r[sel]).sum()) if self.compute_energy else 0.0


def spline_forces_plain(x, a, f, cutoff, box):
    """Readable double loop over all pairs computing eq. (14) (teaching reference, O(N^2))."""
    n = len(x)
    F = np.zeros((n, 2))
    b = (13.0 / 7.0) ** (1.0 / 6.0) * a
    for i in range(n):
        for j in range(i + 1, n):
            d = box.displacement(x[i] - x[j])
            r = float(np.hypot(d[0], d[1]))
            if r >= cutoff:
                continue
            if r <= b:
                k = 1.0
            elif cutoff > b:
                k = (1.0 - ((r * r - b * b) / (cutoff * cutoff - b * b)) ** 2) ** 2
            else:
                k = 0.0
            fij = f * k * ((a / r) ** 13 - (a / r) ** 7) * d / r
            F[i] += fij
            F[j] -= fij
    return F
