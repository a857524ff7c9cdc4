"""Rigid multisphere bodies (section 3.1, eq. 15): a disk made of member particles.

A body has two translational and one rotational degree of freedom.  Members are
ordinary particles (kind ``PROPPANT``) whose positions and velocities are placed
from the body pose; the forces on them are summed into a body force and torque.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def disk_members(radius: float, spacing: float) -> np.ndarray:
    """Body-frame offsets of a two-ring multisphere disk (figure 1).

    The outer ring sits at ``radius - spacing/2`` (so the member surfaces reach
    ``radius``), the inner ring one ``spacing`` further in; each ring has members
    about ``spacing`` apart.  A ring that would be smaller than half a spacing is
    replaced by one central member.
    """
    if radius <= 0 or spacing <= 0:
        raise ValueError(f"disk needs radius > 0 and spacing > 0, got {radius}, {spacing}")
    rings = []
    for rr in (radius - 0.5 * spacing, radius - 1.5 * spacing):
        if rr < 0.5 * spacing:
            rings.append(np.zeros((1, 2)))
            break
        k = max(int(round(2 * np.pi * rr / spacing)), 3)
        phi = 2 * np.pi * np.arange(k) / k
        rings.append(rr * np.column_stack([np.cos(phi), np.sin(phi)]))
    return np.concatenate(rings)


@dataclass
class RigidBodies:
    """Poses, velocities and members of all rigid bodies.

    Attributes
    ----------
    members : ndarray of int, shape (M,)
        Particle indices of all members.
    owner : ndarray of int, shape (M,)
        Body index of each member.
    offsets : ndarray, shape (M, 2)
        Member offsets in the body frame.
    pos, vel : ndarray, shape (B, 2)
        Centre-of-mass positions and velocities.
    angle, omega : ndarray, shape (B,)
        Orientation phi and angular velocity.
    mass, inertia : ndarray, shape (B,)
        m_p and Theta_p of eq. (15).
    radius : ndarray, shape (B,)
        Disk radius R (for overlap checks).
    """

    #: from the scene, not state (:mod:`refsim.checkpoint`): poses and velocities are the state
    checkpoint_derived = ("members", "owner", "offsets", "mass", "inertia", "radius")

    members: np.ndarray
    owner: np.ndarray
    offsets: np.ndarray
    pos: np.ndarray
    vel: np.ndarray
    angle: np.ndarray
    omega: np.ndarray
    mass: np.ndarray
    inertia: np.ndarray
    radius: np.ndarray

    @property
    def n(self) -> int:
        return len(self.pos)

    def arms(self) -> np.ndarray:
        """Lab-frame member offsets r_k - r_i (rotated by the body angle); reused while the
        angles are unchanged (a step asks for them five times, the angles change once)."""
        cached = self.__dict__.get("_arms")
        if cached is not None and np.array_equal(cached[0], self.angle):
            return cached[1]
        c, s = np.cos(self.angle)[self.owner], np.sin(self.angle)[self.owner]
        ox, oy = self.offsets[:, 0], self.offsets[:, 1]
        arm = np.empty((len(ox), 2))
        np.subtract(c * ox, s * oy, out=arm[:, 0])
        np.add(s * ox, c * oy, out=arm[:, 1])
        self.__dict__["_arms"] = (self.angle.copy(), arm)
        return arm

    def force_torque(self, f: np.ndarray):
        """Body force and torque of eq. (15) from the forces on the members.

        Returns
        -------
        F : ndarray, shape (B, 2)
        T : ndarray, shape (B,)   (z component of sum (r_k - r_i) x F_k)
        """
        fm = f[self.members]
        arm = self.arms()
        n = self.n
        F = np.column_stack([np.bincount(self.owner, fm[:, 0], n), np.bincount(self.owner, fm[:, 1], n)])
        T = np.bincount(self.owner, arm[:, 0] * fm[:, 1] - arm[:, 1] * fm[:, 0], n)
        return F, T

    def place(self, state, box, positions: bool = True) -> None:
        """Put member positions (folded into the periodic cell, like every particle) and velocities
        where the body poses say (v = V + omega x arm); ``positions=False``: velocities only."""
        arm = self.arms()
        if positions:
            state.x[self.members] = box.wrap(self.pos[self.owner] + arm)
        state.v[self.members, 0] = self.vel[self.owner, 0] - self.omega[self.owner] * arm[:, 1]
        state.v[self.members, 1] = self.vel[self.owner, 1] + self.omega[self.owner] * arm[:, 0]

    def kick(self, f: np.ndarray, h: float) -> None:
        """Advance body velocities by ``h`` under the member forces (eq. 15)."""
        F, T = self.force_torque(f)
        self.vel += h * F / self.mass[:, None]
        self.omega += h * T / self.inertia

    def drift(self, h: float, box) -> None:
        self.pos += h * self.vel
        self.angle += h * self.omega
        box.wrap(self.pos)

    def momentum(self) -> np.ndarray:
        return (self.mass[:, None] * self.vel).sum(axis=0)

    def angular_momentum(self) -> float:
        return float(np.sum(self.mass * (self.pos[:, 0] * self.vel[:, 1] - self.pos[:, 1] * self.vel[:, 0])
                            + self.inertia * self.omega))

    def kinetic_energy(self) -> float:
        return float(0.5 * np.sum(self.mass * np.einsum("ij,ij->i", self.vel, self.vel))
                     + 0.5 * np.sum(self.inertia * self.omega ** 2))

    def min_gap(self, box) -> tuple[float, int, int]:
        """Smallest centre distance minus (R_i + R_j) over all body pairs, and the pair."""
        if self.n < 2:
            return np.inf, -1, -1
        i, j = np.triu_indices(self.n, 1)
        d = box.displacement(self.pos[i] - self.pos[j])
        gap = np.hypot(d[:, 0], d[:, 1]) - self.radius[i] - self.radius[j]
        k = int(np.argmin(gap))
        return float(gap[k]), int(i[k]), int(j[k])
