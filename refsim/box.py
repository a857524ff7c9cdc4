"""The channel box: periodic along x (the flow), bounded by walls along y.

A space is a displacement and a shift (as in jax-md): :meth:`Box.displacement`
returns minimum-image separations, :meth:`Box.wrap` folds positions back into
the periodic cell.  The box is fully periodic when ``periodic_y`` is true; the
conservation tests use that variant so that there are no walls at all.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def fold(v: np.ndarray, period: float) -> np.ndarray:
    """``v mod period`` in the half-open ``[0, period)``: ``%`` alone rounds a tiny negative value
    to ``period`` itself (``-1e-17 % 1 == 1.0``), which is put at 0, the same point."""
    t = np.mod(v, period)
    t[t >= period] = 0.0
    return t


@dataclass(frozen=True)
class Box:
    """Rectangular 2D box ``[0, lx) x [y_lo, y_hi]``.

    Parameters
    ----------
    lx : float
        Period along x (the flow direction).
    y_lo, y_hi : float
        Extent along y.  With walls, every particle (fixed wall rows included)
        lies in this interval; it is only used to size the neighbour search.
    periodic_y : bool
        If true the box is periodic along y too, with period ``y_hi - y_lo``.
    """

    lx: float
    y_lo: float
    y_hi: float
    periodic_y: bool = False

    def __post_init__(self):
        if not (np.isfinite(self.lx) and self.lx > 0):
            raise ValueError(f"box lx must be a positive finite number, got {self.lx!r}")
        if not (np.isfinite(self.y_lo) and np.isfinite(self.y_hi) and self.y_hi > self.y_lo):
            raise ValueError(f"box needs y_lo < y_hi, got {self.y_lo!r}, {self.y_hi!r}")

    @property
    def ly(self) -> float:
        return self.y_hi - self.y_lo

    @property
    def area(self) -> float:
        return self.lx * self.ly

    def displacement(self, d: np.ndarray) -> np.ndarray:
        """Minimum image of separation vectors ``d`` (shape (..., 2)), in place."""
        d[..., 0] -= self.lx * np.rint(d[..., 0] / self.lx)
        if self.periodic_y:
            d[..., 1] -= self.ly * np.rint(d[..., 1] / self.ly)
        return d

    def wrap(self, x: np.ndarray) -> np.ndarray:
        """Fold positions into the periodic cell ``[0, lx)`` (and ``[y_lo, y_lo + ly)``), in place.

        ``x % lx`` rounds to ``lx`` itself for a tiny negative x (``-1e-17 % 1 == 1.0``): those are
        put at 0, the same point of the cell."""
        x[:, 0] = fold(x[:, 0], self.lx)
        if self.periodic_y:
            x[:, 1] = self.y_lo + fold(x[:, 1] - self.y_lo, self.ly)
        return x
