"""The Groot-Warren DPD pair force as one :class:`refsim.interfaces.ForceModel`.

For a pair at distance ``r < rc``, with ``e_ij = (x_i - x_j) / r``, ``v_ij = v_i - v_j`` and the
weight ``w(r) = 1 - r / rc`` (R. D. Groot & P. B. Warren, J. Chem. Phys. 107, 4423 (1997)):

    F_ij = [ A w(r)                        conservative, soft repulsion
           - gamma w(r)^2 (e_ij . v_ij)    dissipative (friction along the line of centres)
           + sigma w(r) theta_ij / sqrt(dt) ]  e_ij     random, sigma^2 = 2 gamma kT

and ``F_ji = -F_ij``.  The last two terms are a pairwise thermostat (fluctuation-dissipation
gives the temperature kT), so a DPD method needs no :class:`~refsim.interfaces.Thermostat`.

The random numbers ``theta_ij`` have zero mean and unit variance.  They are *not* drawn from a
generator in pair order: each is a hash of ``(min(i, j), max(i, j), step, seed)``.  So the same
pair gets the same number whatever order the neighbour list holds it in, the force is exactly
antisymmetric (momentum is conserved to round-off), a rotated copy of a configuration gets the
rotated forces, and a run is reproducible from its seed (rules 1-2 of ``refsim.interfaces``).
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from refsim.forces import accumulate_component
from refsim.interfaces import ForceModel
from refsim.state import FLUID, WALL

if TYPE_CHECKING:
    from refsim.box import Box
    from refsim.pairs import Pairs
    from refsim.simulation import Simulation
    from refsim.state import ParticleState

Floats = npt.NDArray[np.float64]
Ints = npt.NDArray[np.intp]

_MASK = (1 << 64) - 1


def splitmix64(z: npt.NDArray[np.uint64]) -> npt.NDArray[np.uint64]:
    """SplitMix64 finaliser on a uint64 array (Steele, Lea & Flood 2014); wraps modulo 2^64."""
    z = z + np.uint64(0x9E3779B97F4A7C15)
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    out: npt.NDArray[np.uint64] = z ^ (z >> np.uint64(31))
    return out


def pair_noise(i: Ints, j: Ints, step: int, seed: int) -> Floats:
    """``theta_ij``: uniform on [-sqrt 3, sqrt 3] (mean 0, variance 1), symmetric in (i, j)."""
    lo, hi = np.minimum(i, j).astype(np.uint64), np.maximum(i, j).astype(np.uint64)
    key = splitmix64(np.array([(seed * 0x2545F4914F6CDD1D + step) & _MASK], np.uint64))  # per step
    h = splitmix64((lo << np.uint64(32)) ^ hi ^ key)                                  # per pair
    u = (h >> np.uint64(11)).astype(np.float64) * 2.0 ** -53                         # [0, 1)
    theta: Floats = np.sqrt(3.0) * (2.0 * u - 1.0)
    return theta


class DPDForce(ForceModel):
    """Groot-Warren DPD force (conservative + dissipative + random), see the module docstring.

    Parameters
    ----------
    A : float
        Conservative amplitude between fluid particles (25 kT for rho rc^2 = 4 here).
    gamma, kT : float
        Friction coefficient and temperature; sigma = sqrt(2 gamma kT).
    dt : float
        The integrator's time step (the random force scales as 1 / sqrt(dt)).
    rc : float
        Cut-off: all three terms vanish exactly at ``r >= rc``.
    seed : int
        Seed of the pair random numbers (the method draws it from the scene's rng).
    A_wall, gamma_wall : float, optional
        Amplitude and friction between fluid and wall particles (default ``A``, ``gamma``):
        a stiffer wall keeps the soft fluid out of the fixed rows, more friction reduces slip.
    """

    name = "dpd"

    def __init__(self, A: float = 25.0, gamma: float = 4.5, kT: float = 1.0, dt: float = 0.02, rc: float = 1.0,
                 seed: int = 0, A_wall: float | None = None, gamma_wall: float | None = None,
                 kinds: tuple[tuple[int, int], ...] = ((FLUID, FLUID), (FLUID, WALL))) -> None:
        self.A, self.gamma, self.kT, self.dt, self.cutoff = float(A), float(gamma), float(kT), float(dt), float(rc)
        self.seed, self.kinds = int(seed), tuple(kinds)
        # per (kind_i, kind_j) tables, so the kernel looks them up without branches
        self.amplitude = np.full((3, 3), self.A)
        self.friction = np.full((3, 3), self.gamma)
        for table, value in ((self.amplitude, A_wall), (self.friction, gamma_wall)):
            if value is not None:
                table[FLUID, WALL] = table[WALL, FLUID] = float(value)
        self.noise = np.sqrt(2.0 * self.friction * self.kT)       # sigma^2 = 2 gamma kT, pair by pair
        self.sigma = float(self.noise[FLUID, FLUID])
        self.step = 0                                             # advanced by StepClock
        # hints for the verification kit (refsim.testing): spacing, mass and step of a typical state
        self.typical_spacing, self.typical_mass, self.typical_dt = 0.5 * rc, 1.0, self.dt

    @classmethod
    def example(cls) -> DPDForce:
        """Typical parameters (Groot-Warren's A = 25, gamma = 4.5, kT = 1, rc = 1, dt = 0.02)."""
        return cls()

    def pair_magnitude(self, state: ParticleState, i: Ints, j: Ints, dx: Floats, dy: Floats,
                       r: Floats) -> tuple[Floats, Floats, Floats]:
        """Signed magnitude along e_ij of each pair force (positive = repulsive) and the weight w."""
        w = np.clip(1.0 - r / self.cutoff, 0.0, None)             # exactly 0 at r >= rc (skin pairs)
        inv_r = np.where(r > 0, 1.0 / np.where(r > 0, r, 1.0), 0.0)
        v = state.v
        e_dot_v = ((v[i, 0] - v[j, 0]) * dx + (v[i, 1] - v[j, 1]) * dy) * inv_r
        ki, kj = state.kind[i], state.kind[j]
        theta = pair_noise(i, j, self.step, self.seed)
        return w * (self.amplitude[ki, kj] - self.friction[ki, kj] * w * e_dot_v
                    + self.noise[ki, kj] * theta / np.sqrt(self.dt)), w, inv_r

    def add_forces(self, state: ParticleState, pairs: Pairs, sel: Ints | slice) -> float:
        i, j, r = pairs.i[sel], pairs.j[sel], pairs.r[sel]
        dx, dy = pairs.dx[sel], pairs.dy[sel]
        fm, w, inv_r = self.pair_magnitude(state, i, j, dx, dy, r)
        accumulate_component(state.f[:, 0], i, j, fm * dx * inv_r)  # bincount: no loop over pairs
        accumulate_component(state.f[:, 1], i, j, fm * dy * inv_r)
        A = self.amplitude[state.kind[i], state.kind[j]]
        return float(np.sum(0.5 * A * self.cutoff * w * w))       # conservative energy A rc w^2 / 2


class StepClock:
    """Observer that tells the force which step comes next, so each force evaluation (one per
    step) gets fresh random numbers: ``sim.attach(StepClock(force), 1)``.  Picklable (checkpoints)."""

    def __init__(self, force: DPDForce):
        self.force = force

    def __call__(self, sim: Simulation) -> None:
        self.force.step = sim.step_count + 1


def dpd_forces_plain(x: Floats, v: Floats, kind: Ints, box: Box, model: DPDForce) -> Floats:
    """Readable double loop over all pairs computing the same forces (teaching reference, O(N^2))."""
    n = len(x)
    F = np.zeros((n, 2))
    kinds = {tuple(sorted(k)) for k in model.kinds}
    for i in range(n):
        for j in range(i + 1, n):
            if tuple(sorted((int(kind[i]), int(kind[j])))) not in kinds:
                continue
            d = box.displacement(x[i] - x[j])
            r = float(np.hypot(d[0], d[1]))
            if r >= model.cutoff or r == 0.0:
                continue
            e = d / r
            w = 1.0 - r / model.cutoff
            theta = float(pair_noise(np.array([i]), np.array([j]), model.step, model.seed)[0])
            ki, kj = kind[i], kind[j]
            fij = (model.amplitude[ki, kj] * w - model.friction[ki, kj] * w * w * float(e @ (v[i] - v[j]))
                   + model.noise[ki, kj] * w * theta / np.sqrt(model.dt)) * e
            F[i] += fij
            F[j] -= fij
    return F
