"""Observers attached to a simulation with an interval (``sim.attach(obs, every)``)."""
from __future__ import annotations

import numpy as np

from .state import FLUID

#: the most memory (and ``frames.npz`` size) a run's frames for ``refsim animate`` may take, in MB
MAX_FRAMES_MB = 64.0
#: cells of the fluid velocity grid of a frame across the channel width (along x: in proportion)
FRAME_GRID = 32


class COMVelocity:
    """Centre-of-mass velocity (x component) of all mobile particles, every ``interval`` steps (figure 4)."""

    def __init__(self):
        self.t: list[float] = []
        self.v: list[float] = []

    def __call__(self, sim) -> None:
        self.t.append(sim.time)
        self.v.append(float(sim.com_velocity()[0]))

    def arrays(self):
        return np.asarray(self.t), np.asarray(self.v)


class ProppantSpread:
    """Mean distance of the proppant disks from the centre line, in half-widths: a structural
    observable.  The arrangement of the disks keeps relaxing long after the momentum has
    (the design card), so steady state is declared only when this series is stationary too."""

    checkpoint_derived = ("w",)     # from the scene (refsim.checkpoint): not state

    def __init__(self, w: float):
        self.w = float(w)
        self.v: list[float] = []

    def __call__(self, sim) -> None:
        y = sim.bodies.pos[:, 1]
        self.v.append(float(np.mean(np.abs(2.0 * y / self.w - 1.0))))


class VelocityProfile:
    """Velocity profile across the channel in ``n_layers`` equal layers parallel to the flow.

    Each call bins the x velocity of fluid particles and proppant members by y over
    ``[0, w]`` and adds to the current block; a block closes every ``block`` calls, so
    the time average can be taken over the steady part only (:meth:`average`).
    :meth:`snapshot` records an instantaneous profile (see ``Scene.profile_every``).
    """

    checkpoint_derived = ("w", "n_layers", "block", "edges", "y")   # from the scene: not state

    def __init__(self, w: float, n_layers: int, block: int = 50):
        self.w, self.n_layers, self.block = float(w), int(n_layers), int(block)
        self.edges = np.linspace(0.0, self.w, self.n_layers + 1)
        self.y = 0.5 * (self.edges[1:] + self.edges[:-1])
        self.block_t: list[float] = []
        self.block_sum: list[np.ndarray] = []
        self.block_cnt: list[np.ndarray] = []
        self._sum = np.zeros(self.n_layers)
        self._cnt = np.zeros(self.n_layers)
        self._n = 0
        self.snapshots: list[dict] = []

    def _bin(self, sim):
        st = sim.state
        sel = sim.mobile_idx
        with np.errstate(invalid="ignore"):
            k = np.nan_to_num(np.floor(st.x[sel, 1] / self.w * self.n_layers), nan=-1.0,
                              posinf=-1.0, neginf=-1.0).astype(np.intp)
        ok = (k >= 0) & (k < self.n_layers)
        s = np.bincount(k[ok], st.v[sel, 0][ok], self.n_layers)
        c = np.bincount(k[ok], minlength=self.n_layers).astype(float)
        return s, c

    def __call__(self, sim) -> None:
        s, c = self._bin(sim)
        self._sum += s
        self._cnt += c
        self._n += 1
        if self._n == self.block:
            self.block_t.append(sim.time)
            self.block_sum.append(self._sum.copy())
            self.block_cnt.append(self._cnt.copy())
            self._sum[:] = 0.0
            self._cnt[:] = 0.0
            self._n = 0

    def snapshot(self, sim) -> None:
        """Keep the instantaneous profile ``{time, y, v}``."""
        s, c = self._bin(sim)
        self.snapshots.append({"time": float(sim.time), "y": self.y.tolist(),
                               "v": (s / np.maximum(c, 1)).tolist()})

    def average(self, t_from: float = 0.0):
        """Time-averaged profile over blocks ending after ``t_from``; also the per-block
        standard error of each layer.  Returns ``(y, v, v_stderr)``."""
        t = np.asarray(self.block_t)
        use = t > t_from
        if not use.any():
            use = np.ones(len(t), bool)
        if not len(t):
            v = self._sum / np.maximum(self._cnt, 1)
            return self.y, v, np.full(self.n_layers, np.nan)
        S = np.asarray(self.block_sum)[use]
        C = np.asarray(self.block_cnt)[use]
        v = S.sum(0) / np.maximum(C.sum(0), 1)
        per = S / np.maximum(C, 1)
        nb = len(per)
        err = per.std(0, ddof=1) / np.sqrt(nb) if nb > 1 else np.full(self.n_layers, np.nan)
        return self.y, v, err


class Frames:
    """Frames of a run for ``refsim animate`` (``Scene.snapshots_every``): at each call the time, the
    centre-of-mass velocity, every disk's centre, angle and angular velocity, and the fluid velocity
    averaged on a grid of ``FRAME_GRID`` cells across the width w (square cells, periodic in x),
    kept in float32 arrays allocated once for ``capacity`` frames (:meth:`megabytes` bounds them
    before the run starts)."""

    checkpoint_derived = ("w", "lx", "nx", "ny", "capacity", "n_bodies")

    def __init__(self, w: float, lx: float, capacity: int, n_bodies: int, grid: int = FRAME_GRID):
        self.w, self.lx = float(w), float(lx)
        self.ny = int(grid)
        self.nx = max(1, int(round(self.lx / self.w * self.ny)))
        self.capacity, self.n_bodies = int(capacity), int(n_bodies)
        self.count = 0
        self.time = np.zeros(self.capacity)
        self.com_velocity = np.zeros(self.capacity)
        self.disk_xy = np.zeros((self.capacity, self.n_bodies, 2), np.float32)
        self.disk_angle = np.zeros((self.capacity, self.n_bodies), np.float32)
        self.disk_omega = np.zeros((self.capacity, self.n_bodies), np.float32)
        self.fluid_velocity = np.zeros((self.capacity, self.ny, self.nx, 2), np.float32)

    @staticmethod
    def megabytes(capacity: int, n_bodies: int, lx_over_w: float, grid: int = FRAME_GRID) -> float:
        """The memory ``capacity`` frames take, in MB (10^6 bytes)."""
        nx = max(1, int(round(lx_over_w * grid)))
        per = 16 + 16 * n_bodies + 8 * grid * nx
        return capacity * per / 1e6

    def __call__(self, sim) -> None:
        k = self.count
        if k >= self.capacity:
            return
        st = sim.state
        self.time[k] = sim.time
        self.com_velocity[k] = float(sim.com_velocity()[0])
        if self.n_bodies:
            b = sim.bodies
            self.disk_xy[k] = b.pos
            self.disk_angle[k] = b.angle
            self.disk_omega[k] = b.omega
        fl = np.nonzero(st.kind == FLUID)[0]
        x, y = st.x[fl, 0], st.x[fl, 1]
        ix = np.floor(np.mod(x, self.lx) / self.lx * self.nx).astype(np.intp).clip(0, self.nx - 1)
        iy = np.floor(y / self.w * self.ny).astype(np.intp).clip(0, self.ny - 1)
        cell = iy * self.nx + ix
        n = self.nx * self.ny
        cnt = np.maximum(np.bincount(cell, minlength=n), 1)
        for c in (0, 1):
            self.fluid_velocity[k, :, :, c] = (np.bincount(cell, st.v[fl, c], n) / cnt).reshape(self.ny, self.nx)
        self.count = k + 1

    def arrays(self) -> dict:
        """The frames kept so far, as ``frames.npz`` holds them."""
        k = self.count
        return {"time": self.time[:k], "com_velocity": self.com_velocity[:k], "disk_xy": self.disk_xy[:k],
                "disk_angle": self.disk_angle[:k], "disk_omega": self.disk_omega[:k],
                "fluid_velocity": self.fluid_velocity[:k],
                "extent": np.array([0.0, self.lx, 0.0, self.w])}
