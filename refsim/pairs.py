"""Neighbour pairs under the minimum image, with a Verlet skin.

Size: the neighbour list and its two finders (kd-tree, cell list) keep one contract (the pair order
the force sums depend on); they stay together.

Pairs are stored as two index arrays ``i < j`` (no self pairs, each pair once).
A :class:`NeighbourList` finds all pairs within ``cutoff + skin`` and reuses them
until some particle has moved more than half the skin since the last build, so
every pair closer than ``cutoff`` is always in the list.  Pairs in the skin are
kept: force kernels must give exactly zero beyond their cut-off.

Two finders are provided and tested equal to brute force:
:func:`pairs_kdtree` (SciPy's cKDTree with a periodic ``boxsize``) and
:func:`pairs_cells` (a vectorized NumPy cell list).  ``refsim bench`` measures
both; the kd-tree is the default because it was faster at every N we measured.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from .box import Box, fold


def pairs_brute(x: np.ndarray, box: Box, cutoff: float) -> np.ndarray:
    """All pairs ``(i, j)``, ``i < j``, with minimum-image distance < ``cutoff``.

    O(N^2) reference used by the tests; returns an (M, 2) array sorted by (i, j).
    """
    n = len(x)
    i, j = np.triu_indices(n, k=1)
    d = box.displacement(x[i] - x[j])
    keep = np.einsum("ij,ij->i", d, d) < cutoff * cutoff
    return np.stack([i[keep], j[keep]], axis=1)


def _tree_coords(x: np.ndarray, box: Box, cutoff: float):
    y0 = box.y_lo
    # cKDTree requires 0 <= coordinate < boxsize (box.fold: '%' alone can give the period itself)
    if box.periodic_y:
        pts = np.column_stack([fold(x[:, 0], box.lx), fold(x[:, 1] - y0, box.ly)])
        size = [box.lx, box.ly]
    else:
        ymin = min(float(x[:, 1].min()), y0) if len(x) else y0
        ymax = max(float(x[:, 1].max()), box.y_hi) if len(x) else box.y_hi
        pts = np.column_stack([fold(x[:, 0], box.lx), x[:, 1] - ymin])
        span = ymax - ymin
        size = [box.lx, max(2.0 * span, span + 2.0 * cutoff + 1.0)]  # never wraps in y
    return pts, size


def pairs_kdtree(x: np.ndarray, box: Box, cutoff: float) -> np.ndarray:
    """All pairs within ``cutoff`` using ``scipy.spatial.cKDTree`` (periodic boxsize)."""
    if cutoff * 2 > box.lx or (box.periodic_y and cutoff * 2 > box.ly):
        raise ValueError(f"cut-off {cutoff:.4g} is more than half the periodic box; "
                         "the minimum image would be ambiguous")
    pts, size = _tree_coords(x, box, cutoff)
    tree = cKDTree(pts, boxsize=size, balanced_tree=False, compact_nodes=False)  # faster build, same pairs
    p = tree.query_pairs(cutoff, output_type="ndarray")
    return p.astype(np.intp, copy=False)


def pairs_cells(x: np.ndarray, box: Box, cutoff: float) -> np.ndarray:
    """All pairs within ``cutoff`` by a vectorized cell list.

    Particles are binned in cells of side >= ``cutoff``; each cell is paired with
    itself and four of its eight neighbours (a half stencil), candidate pairs are
    expanded with ``np.repeat`` and filtered by distance.
    """
    pts, _ = _tree_coords(x, box, cutoff)
    n = len(pts)
    nx = max(int(box.lx // cutoff), 1)
    ly = box.ly if box.periodic_y else pts[:, 1].max() + 1e-12 if n else 1.0
    ny = max(int(ly // cutoff), 1)
    if nx < 3 or (box.periodic_y and ny < 3):
        return pairs_brute(x, box, cutoff)
    cx = np.minimum((pts[:, 0] / (box.lx / nx)).astype(np.intp), nx - 1)
    cy = np.minimum((pts[:, 1] / (ly / ny)).astype(np.intp), ny - 1)
    cell = cy * nx + cx
    order = np.argsort(cell, kind="stable")
    counts = np.bincount(cell, minlength=nx * ny)
    start = np.concatenate([[0], np.cumsum(counts)[:-1]])
    out = []
    for ox, oy in ((0, 0), (1, 0), (-1, 1), (0, 1), (1, 1)):
        ncx = (cx + ox) % nx
        ncy = cy + oy
        if box.periodic_y:
            ncy = ncy % ny
            valid = np.ones(n, bool)
        else:
            valid = (ncy >= 0) & (ncy < ny)
        idx = np.nonzero(valid)[0]
        nc = ncy[idx] * nx + ncx[idx]
        cnt = counts[nc]
        ii = np.repeat(idx, cnt)
        first = np.repeat(start[nc] - np.concatenate([[0], np.cumsum(cnt)[:-1]]), cnt)
        jj = order[first + np.arange(len(ii))]
        if (ox, oy) == (0, 0):
            keep = jj > ii
            ii, jj = ii[keep], jj[keep]
        d = box.displacement(x[ii] - x[jj])
        keep = np.einsum("ij,ij->i", d, d) < cutoff * cutoff
        out.append(np.stack([ii[keep], jj[keep]], axis=1))
    p = np.concatenate(out)
    p.sort(axis=1)
    return p


FINDERS = {"kdtree": pairs_kdtree, "cells": pairs_cells, "brute": pairs_brute}


#: order of the (unordered) kind categories in a built pair list; pairs are grouped by
#: category so that a force model acting on adjacent categories sees one contiguous slice
CATEGORY_ORDER = ((0, 0), (0, 1), (0, 2), (1, 2), (2, 2), (1, 1))


def _category(ki, kj):
    lo, hi = np.minimum(ki, kj), np.maximum(ki, kj)
    code = lo.astype(np.int64) * 8 + hi
    rank = np.full(64, len(CATEGORY_ORDER), np.int64)
    for r, (a, b) in enumerate(CATEGORY_ORDER):
        rank[a * 8 + b] = r
    return rank[code]


_DROP = len(CATEGORY_ORDER) + 1       # after the categories and the "other kinds" rank
_BOTH_BODY = 8                         # flag bit of a key: both ends are body members


def _pair_codes(state):
    """The 5-bit code of each particle (kind, fixed, in a body) and the table from a pair's 10-bit key
    to its category rank (:data:`_DROP` for fixed-fixed) with the flag :data:`_BOTH_BODY`."""
    kind = state.kind.astype(np.intp)
    if len(kind) and int(kind.max()) >= 8:
        raise ValueError("particle kinds must be < 8")
    in_body = state.body >= 0
    code = kind | (state.fixed.astype(np.intp) << 3) | (in_body.astype(np.intp) << 4)
    keys = np.arange(1024)
    ci, cj = keys >> 5, keys & 31
    rank_of = _category(ci & 7, cj & 7)
    rank_of[((ci >> 3) & 1).astype(bool) & ((cj >> 3) & 1).astype(bool)] = _DROP
    both_body = ((ci >> 4) & 1).astype(bool) & ((cj >> 4) & 1).astype(bool)
    lookup = (rank_of | np.where(both_body, _BOTH_BODY, 0)).astype(np.uint8)
    return code, lookup


def _group_pairs(i, j, state, kernel=None):
    """Drop the pairs that never matter (two fixed particles, two members of one body) and group
    the rest by kind category (:data:`CATEGORY_ORDER`), keeping the finder's order within a category.

    One small code per particle (kind, fixed, in a body: 5 bits) makes a 10-bit key per pair; one
    table lookup turns the key into the category rank (``_DROP`` for fixed-fixed pairs) and a flag
    for "both in a body", and only the flagged pairs are compared body by body.  The pairs are then
    stably sorted by rank, the dropped ones left out.  Returns ``i, j`` and the
    start of each category in them (``len(CATEGORY_ORDER) + 2`` offsets: the categories, then pairs
    of other kinds, then the end).  ``kernel = "compiled"``: the same by its compiled twin
    (:func:`refsim.compiled.group_pairs`, one counting sort: the same pairs in the same order)."""
    code, lookup = _pair_codes(state)
    if kernel == "compiled":
        from .compiled import group_pairs
        return group_pairs(np.ascontiguousarray(i), np.ascontiguousarray(j), code, state.body, lookup,
                           _DROP, _BOTH_BODY)
    key = code.take(i)                 # intp keys: take needs no index conversion
    key <<= 5
    key |= code.take(j)
    rank = lookup.take(key)
    del key                            # peak memory: every pair-sized temporary goes as soon as it can
    cand = np.flatnonzero(rank & _BOTH_BODY)
    rank &= _BOTH_BODY - 1
    if len(cand):
        body = state.body
        rank[cand[body.take(i.take(cand)) == body.take(j.take(cand))]] = _DROP
    # the stable sort by rank, as the pairs of each rank in turn (a third of np.argsort's time)
    parts = [np.flatnonzero(rank == r) for r in range(_DROP)]
    starts = np.concatenate([[0], np.cumsum([len(q) for q in parts])])
    order = np.concatenate(parts)
    del parts, rank
    return i.take(order), j.take(order), starts


class Pairs:
    """The current pair list and its per-step geometry.

    Attributes
    ----------
    i, j : ndarray of intp
        Pair indices, ``i < j``, grouped by kind category (:data:`CATEGORY_ORDER`).
    dx, dy : ndarray, shape (M,)
        Minimum-image separations ``x[i] - x[j]`` by component (updated by :meth:`update`).
    dr : ndarray, shape (M, 2)
        The same as an (M, 2) view.
    r2 : ndarray, shape (M,)
        Squared pair distances.
    r : ndarray, shape (M,)
        Pair distances, computed on first use after each :meth:`update` (the spline force
        needs only ``r2``).
    wrap_x : slice or ndarray or None
        The pairs that may need the periodic image in x before the next rebuild (set by
        :class:`NeighbourList`, which bounds how far particles move); ``None`` = all pairs.
    category_starts : ndarray or None
        Where each kind category of :data:`CATEGORY_ORDER` starts in ``i, j`` (then the pairs of
        other kinds, then the end), as :func:`_group_pairs` returns; ``None`` for pairs in any order.
    """

    #: ``"compiled"``: :meth:`update` runs its compiled twin (set by :func:`refsim.kernels.apply` on
    #: the neighbour list, which hands it to every list it builds); else the NumPy loop
    kernel = None

    def __init__(self, i: np.ndarray, j: np.ndarray, wrap_x=None, category_starts=None):
        self.i = np.ascontiguousarray(i, dtype=np.intp)
        self.j = np.ascontiguousarray(j, dtype=np.intp)
        m = len(self.i)
        self._d = np.zeros((2, m))
        self.dx, self.dy = self._d[0], self._d[1]
        self.dr = self._d.T
        self.r2 = np.zeros(m)
        self._r = np.zeros(m)
        self._r_valid = False
        self._select: dict = {}
        self.wrap_x = wrap_x
        self.category_starts = category_starts
        #: whether :meth:`update` has filled ``dx, dy, r2`` (a pair list restored from a checkpoint
        #: holds only ``i, j``)
        self.geometry_valid = False

    def __len__(self):
        return len(self.i)

    @property
    def r(self) -> np.ndarray:
        if not self._r_valid:
            np.sqrt(self.r2, out=self._r)
            self._r_valid = True
        return self._r

    def update(self, x: np.ndarray, box: Box) -> None:
        """Recompute separations ``x_i - x_j`` under the minimum image for the current positions.

        Blocked (:data:`refsim.forces.CHUNK` pairs at a time): the gathers of both ends, the
        difference and ``r^2`` of a block are done while the block is in cache, so every pair array
        is written once.  The periodic image in x is taken only where :attr:`wrap_x` says a pair
        can straddle the box edge (in y only for a periodic y)."""
        if self.kernel == "compiled":
            return self._update_compiled(x, box)
        from . import forces
        m = len(self.i)
        X = np.ascontiguousarray(x[:, 0])
        Y = np.ascontiguousarray(x[:, 1])
        w = self.wrap_x
        wrap_all = w is None
        tmp = np.empty(min(m, forces.CHUNK))
        for s in forces.chunks(m):
            ii, jj, t = self.i[s], self.j[s], tmp[: s.stop - s.start]
            # mode="clip" lets take write into ``out`` unbuffered (the indices are valid by construction)
            for col, d, image in ((X, self.dx[s], box.lx if wrap_all else 0.0),
                                  (Y, self.dy[s], box.ly if box.periodic_y else 0.0)):
                col.take(ii, out=d, mode="clip")
                d -= col.take(jj, out=t, mode="clip")
                if image:
                    _minimum_image(d, image, t)
            r2 = np.multiply(self.dx[s], self.dx[s], out=self.r2[s])
            r2 += np.multiply(self.dy[s], self.dy[s], out=t)
        if not wrap_all and not (isinstance(w, slice) and w.start == w.stop):
            d = self.dx[w]
            d -= np.rint(d * (1.0 / box.lx)) * box.lx
            self.dx[w] = d
            dy = self.dy[w]
            self.r2[w] = d * d + dy * dy
        self._r_valid = False
        self.geometry_valid = True

    def _update_compiled(self, x: np.ndarray, box: Box) -> None:
        """:meth:`update` by its compiled twins (:func:`refsim.compiled.pair_geometry`,
        :func:`refsim.compiled.wrap_x`): the same operations per pair, the same bits."""
        from .compiled import pair_geometry, wrap_x
        w = self.wrap_x
        wrap_all = w is None
        lx, ly = float(box.lx), float(box.ly) if box.periodic_y else 1.0
        pair_geometry(np.ascontiguousarray(x), self.i, self.j, self.dx, self.dy, self.r2, lx, 1.0 / lx,
                      wrap_all, ly, 1.0 / ly, bool(box.periodic_y))
        if not wrap_all:
            if isinstance(w, slice):
                wrap_x(_NO_INDEX, w.start, w.stop, self.dx, self.dy, self.r2, lx, 1.0 / lx)
            elif len(w):
                wrap_x(np.ascontiguousarray(w, dtype=np.intp), 0, 0, self.dx, self.dy, self.r2, lx, 1.0 / lx)
        self._r_valid = False
        self.geometry_valid = True

    def __getstate__(self):
        d = self.__dict__.copy()
        d.pop("_sums", None)            # incidence matrices (refsim.forces.pair_sums): rebuilt on use
        d.pop("_caches", None)          # force models' per-list arrays (e.g. the SPH force's): the same
        return d

    def select(self, key, kind: np.ndarray, kinds) -> np.ndarray:
        """Pairs whose (unordered) kind pair is in ``kinds``, cached per build: a ``slice`` when
        they are contiguous (the usual case, see :data:`CATEGORY_ORDER`), else an index array."""
        sel = self._select.get(key)
        cs = getattr(self, "category_starts", None)      # None in a pair list pickled before it existed
        if sel is None and cs is not None and cs[-1] == cs[-2]:      # grouped, no pairs of other kinds
            wanted = {tuple(sorted(map(int, k))) for k in kinds}
            parts = [np.arange(cs[r], cs[r + 1]) for r, cat in enumerate(CATEGORY_ORDER) if cat in wanted]
            sel = as_slice(np.concatenate(parts) if parts else np.zeros(0, np.intp))
            self._select[key] = sel
        if sel is None:
            ki, kj = kind[self.i], kind[self.j]
            m = np.zeros(len(self.i), bool)
            for a, b in kinds:
                m |= ((ki == a) & (kj == b)) | ((ki == b) & (kj == a))
            sel = as_slice(np.nonzero(m)[0])
            self._select[key] = sel
        return sel


_NO_INDEX = np.zeros(0, np.intp)


def _minimum_image(d: np.ndarray, period: float, buf: np.ndarray) -> None:
    np.multiply(d, 1.0 / period, out=buf)
    np.rint(buf, out=buf)
    buf *= period
    d -= buf


def as_slice(idx: np.ndarray):
    """A sorted index array as a slice when it is contiguous (views instead of gathers)."""
    if len(idx) == 0:
        return slice(0, 0)
    if idx[-1] - idx[0] + 1 == len(idx):
        return slice(int(idx[0]), int(idx[-1]) + 1)
    return idx


class NeighbourList:
    """Verlet neighbour list: pairs within ``cutoff + skin``, rebuilt on demand.

    Pairs between two fixed particles and between members of the same rigid body
    are excluded at build time (they never exert forces that matter).

    Rebuild rule.  With ``d_k`` the displacement of particle k since the last build and
    any common shift ``s``, ``|d_i - d_j| <= |d_i - s| + |d_j - s|``.  Taking ``s`` the
    midrange of the displacements (per component) and ``e1 >= e2`` the two largest
    ``|d_k - s|``, no pair left out (farther than ``cutoff + skin`` at the build) can have
    come closer than ``cutoff`` while ``e1 + e2 <= skin``.  This is the textbook rule
    (``max |d_k| <= skin / 2``) made blind to a uniform drift, so a channel flow rebuilds
    about half as often.  The list is also rebuilt when a particle has moved more than
    :attr:`max_drift` (which bounds the pairs that can straddle the periodic edge, see
    :attr:`Pairs.wrap_x`).

    Parameters
    ----------
    cutoff : float
        Largest interaction range of the force models.
    skin : float
        Verlet skin.
    finder : {"kdtree", "cells", "brute"}
    """

    #: the kernel of the per-step pair geometry (:attr:`Pairs.kernel`), set by
    #: :func:`refsim.kernels.apply`; not run state
    kernel = None
    checkpoint_transient = ("kernel",)
    #: from the scene (:mod:`refsim.checkpoint`): a checkpoint may not change them
    checkpoint_derived = ("cutoff", "skin", "finder", "max_drift")

    def __init__(self, cutoff: float, skin: float, finder: str = "kdtree"):
        if cutoff <= 0 or skin < 0:
            raise ValueError(f"neighbour list needs cutoff > 0 and skin >= 0, got {cutoff}, {skin}")
        if finder not in FINDERS:
            raise ValueError(f"finder must be one of {sorted(FINDERS)}, got {finder!r}")
        self.cutoff, self.skin, self.finder = float(cutoff), float(skin), finder
        #: largest single-particle displacement between rebuilds
        self.max_drift = 2.0 * self.skin + 0.5 * self.cutoff
        self.pairs: Pairs | None = None
        self._x0 = None
        self.n_builds = 0
        self.n_updates = 0

    def needs_rebuild(self, x: np.ndarray, box: Box) -> bool:
        if self.pairs is None or self._x0 is None or len(self._x0) != len(x):
            return True
        n = len(x)
        if n < 2:
            return False
        d = box.displacement(x - self._x0)
        d2 = np.einsum("ij,ij->i", d, d)
        top = float(d2.max())
        if top <= 0.25 * self.skin ** 2:        # the textbook rule already says "still valid"
            return False
        if top > self.max_drift ** 2:
            return True
        for c in (d[:, 0], d[:, 1]):     # per column: a reduction along axis 0 of (n, 2) is 10x slower
            c -= 0.5 * (c.max() + c.min())
        e2 = np.einsum("ij,ij->i", d, d)
        k = int(np.argmax(e2))           # the two largest: the largest, then the largest of the rest
        e1 = float(e2[k])
        e2[k] = -1.0
        return float(np.sqrt(e1) + np.sqrt(e2.max())) > self.skin

    def build(self, state, box: Box) -> Pairs:
        if not np.isfinite(state.x).all():
            bad = np.nonzero(~np.isfinite(state.x).all(axis=1))[0]
            raise FloatingPointError(f"non-finite positions of particles {bad[:10].tolist()}")
        reach = self.cutoff + self.skin
        self.pairs = None           # the old list (and its incidence matrices) go before the new is made
        p = FINDERS[self.finder](state.x, box, reach)
        i, j, starts = _group_pairs(p[:, 0], p[:, 1], state, self.kernel)
        del p
        # pairs that can straddle the periodic x edge before the next rebuild: those with a particle
        # within reach + max_drift of the edge.  Any other particle moves less than max_drift, so it
        # is not wrapped, and its pair separation (< reach + 2 max_drift < lx / 2) is the raw one.
        xs = state.x[:, 0] % box.lx
        margin = reach + self.max_drift
        if 2.0 * (reach + 2.0 * self.max_drift) < box.lx:
            near = (xs < margin) | (xs > box.lx - margin)
            wrap = as_slice(np.flatnonzero(near.take(i) | near.take(j)))
        else:
            wrap = None
        self.pairs = Pairs(i, j, wrap_x=wrap, category_starts=starts)
        if self.kernel is not None:
            self.pairs.kernel = self.kernel
        self._x0 = state.x.copy()
        self.n_builds += 1
        return self.pairs

    def update(self, state, box: Box) -> Pairs:
        """Rebuild if needed, then refresh separations; returns the current :class:`Pairs`."""
        if self.needs_rebuild(state.x, box):
            self.build(state, box)
        self.pairs.update(state.x, box)
        self.n_updates += 1
        return self.pairs
