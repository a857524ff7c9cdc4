"""Particle state as a structure of arrays (float64, positions shape (N, 2))."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: Particle kinds.  Wall particles are fixed; proppant particles are members of rigid bodies.
FLUID, WALL, PROPPANT = 0, 1, 2
KIND_NAMES = {FLUID: "fluid", WALL: "wall", PROPPANT: "proppant"}


@dataclass
class ParticleState:
    """Positions, velocities and attributes of all particles.

    Attributes
    ----------
    x, v : ndarray, shape (N, 2)
        Positions and velocities.
    m : ndarray, shape (N,)
        Particle masses (for proppant members, the body mass shared evenly).
    kind : ndarray of int8, shape (N,)
        ``FLUID``, ``WALL`` or ``PROPPANT``.
    fixed : ndarray of bool, shape (N,)
        Particles that never move (the wall rows).
    body : ndarray of int, shape (N,)
        Rigid-body index of a proppant member, ``-1`` otherwise.
    f : ndarray, shape (N, 2)
        Force accumulator, filled by the force models each step.
    """

    #: from the scene, not state: a checkpoint's must equal the fresh build's (:mod:`refsim.checkpoint`)
    checkpoint_derived = ("m", "kind", "fixed", "body")

    x: np.ndarray
    v: np.ndarray
    m: np.ndarray
    kind: np.ndarray
    fixed: np.ndarray = None
    body: np.ndarray = None
    f: np.ndarray = field(default=None, repr=False)

    def __post_init__(self):
        self.x = np.ascontiguousarray(self.x, dtype=np.float64).reshape(-1, 2)
        n = len(self.x)
        self.v = np.ascontiguousarray(self.v, dtype=np.float64).reshape(n, 2)
        self.m = np.broadcast_to(np.asarray(self.m, dtype=np.float64), (n,)).copy()
        self.kind = np.broadcast_to(np.asarray(self.kind, dtype=np.int8), (n,)).copy()
        self.fixed = (self.kind == WALL) if self.fixed is None else np.asarray(self.fixed, bool).copy()
        self.body = np.full(n, -1, dtype=np.int64) if self.body is None else np.asarray(self.body, np.int64).copy()
        self.f = np.zeros((n, 2)) if self.f is None else np.asarray(self.f, np.float64).reshape(n, 2)

    @property
    def n(self) -> int:
        return len(self.x)

    @property
    def free(self) -> np.ndarray:
        """Mask of particles integrated one by one: not fixed and not in a rigid body."""
        return ~self.fixed & (self.body < 0)

    @property
    def mobile(self) -> np.ndarray:
        """Mask of particles that move (fluid and proppant members)."""
        return ~self.fixed

    def copy(self) -> "ParticleState":
        return ParticleState(self.x.copy(), self.v.copy(), self.m.copy(), self.kind.copy(),
                             self.fixed.copy(), self.body.copy(), self.f.copy())

    def subset(self, mask) -> "ParticleState":
        return ParticleState(self.x[mask], self.v[mask], self.m[mask], self.kind[mask],
                             self.fixed[mask], self.body[mask], self.f[mask])
