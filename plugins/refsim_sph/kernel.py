"""The Lucy weighting function (18) and its lattice sums.

``psi(r) = 5 / (pi h^2) (1 + 3 r/h) (1 - r/h)^3`` for ``0 <= r <= h``, 0 beyond, where
``h = a_cut`` is the smoothing length *and* the support (section 3.2).  It is normalised in
2D (``int psi d^2r = 1``) and has a continuous first derivative that vanishes at ``r = 0``
and at ``r = h``:

``psi'(r) = -12 (5 / (pi h^2)) (r / h^2) (1 - r/h)^2``.

The force pass only ever needs ``psi'(r) / r``, which is regular at ``r = 0``
(:func:`lucy_dpsi_over_r`), so no pair distance is ever divided by.
"""
from __future__ import annotations

import numpy as np


def lucy_norm(h: float) -> float:
    """The prefactor ``5 / (pi h^2)`` of eq. (18)."""
    return 5.0 / (np.pi * h * h)


def lucy(r, h: float):
    """Lucy kernel psi(r) of eq. (18); exactly 0 for ``r >= h``."""
    q = np.minimum(np.asarray(r, dtype=float) / h, 1.0)
    om = 1.0 - q
    return lucy_norm(h) * (1.0 + 3.0 * q) * om * om * om


def lucy_dpsi(r, h: float):
    """Derivative psi'(r) of eq. (18) (<= 0); exactly 0 for ``r >= h``."""
    r = np.asarray(r, dtype=float)
    q = np.minimum(r / h, 1.0)
    om = 1.0 - q
    return -12.0 * lucy_norm(h) * q / h * om * om


def lucy_dpsi_over_r(r, h: float):
    """``psi'(r) / r = -12 (5 / (pi h^2)) (1 - r/h)^2 / h^2``, regular at r = 0, 0 for r >= h."""
    q = np.minimum(np.asarray(r, dtype=float) / h, 1.0)
    om = 1.0 - q
    return (-12.0 * lucy_norm(h) / (h * h)) * om * om


def lucy_with_gradient(r, h: float, out=None):
    """``(psi(r), psi'(r) / r)`` sharing one evaluation of ``1 - r/h`` (the hot path); written into
    ``out = (psi, dpsi_over_r)`` if given (e.g. blocks of the whole pair arrays)."""
    w, om2 = (None, None) if out is None else out
    om = np.multiply(np.asarray(r, dtype=float), 1.0 / h)
    np.minimum(om, 1.0, out=om)
    np.subtract(1.0, om, out=om)
    om2 = np.multiply(om, om, out=om2)
    c = lucy_norm(h)
    w = np.multiply(om, 3.0, out=w)          # (c (4 - 3 om)) om^2 om, in place
    np.subtract(4.0, w, out=w)
    w *= c
    w *= om2
    w *= om
    om2 *= -12.0 * c / (h * h)
    return w, om2


def lattice_density(h_over_a0: float, shift: float = 0.0, n_images: int | None = None) -> float:
    """Density sum ``sum_j m psi(r_j)`` over an infinite square lattice, in units of m / a0^2.

    ``shift`` displaces row ``k`` along x by ``k * shift`` (a uniformly sheared lattice, the
    state of the fluid lattice in a channel flow once its rows have slid past each other).
    At ``h = 2.5 a0`` the unsheared sum is 1 + 2.8e-4 and the sheared one stays in
    [1 + 2.8e-4, 1 + 2.0e-3].
    """
    k = int(np.ceil(h_over_a0)) + 2 if n_images is None else n_images
    i = np.arange(-k - int(abs(shift) * k) - 1, k + int(abs(shift) * k) + 2)
    j = np.arange(-k, k + 1)
    I, J = np.meshgrid(i, j)
    x = (I + shift * J).ravel()
    y = J.ravel().astype(float)
    return float(lucy(np.hypot(x, y), h_over_a0).sum())


def lattice_shear_factor(h_over_a0: float, shift: float = 0.0) -> float:
    """Shear viscosity of the discrete viscous term of (19) on a square lattice, over nu.

    For ``v_x = v_x(y)`` the viscous acceleration of (17), (19) at a lattice site is
    ``nu lambda v_x''`` with ``lambda = -4 sum_j (x_j^2 y_j^2 / r_j^3) psi'(r_j) a0^2``; the
    continuum integral gives ``lambda = 1`` exactly (the factor 16 of (19) is chosen for that),
    a square lattice does not: at ``h = 2.5 a0``, lambda = 0.877 (rows aligned), 0.969
    (rows half a spacing apart), 0.916 averaged over the sliding of the rows.
    """
    k = int(np.ceil(h_over_a0)) + 2
    i = np.arange(-k - int(abs(shift) * k) - 1, k + int(abs(shift) * k) + 2)
    j = np.arange(-k, k + 1)
    I, J = np.meshgrid(i, j)
    x = (I + shift * J).ravel()
    y = J.ravel().astype(float)
    r = np.hypot(x, y)
    return float(-4.0 * np.sum(x * x * y * y * lucy_dpsi_over_r(r, h_over_a0) / np.maximum(r * r, 1e-300)))
