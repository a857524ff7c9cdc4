"""The channel scene of section 4, built as particles.

Geometry (all methods): the fluid fills the square ``0 <= x < w, 0 <= y <= w``
with a square lattice of spacing ``a0`` (``n`` rows at ``y = (k + 1/2) a0``, so
``w = n a0``); each wall is two rows of fixed particles at ``y = -a0/2, -3a0/2``
and ``w + a0/2, w + 3a0/2``.  ``w`` (the nominal channel width reported in results)
is therefore the distance between the two planes half a spacing outside the outer
fluid rows; the no-slip plane each method actually produces is measured from the
profile (zeros of the fitted parabola) and reported beside it.

Proppant disks of radius ``R`` are placed at random without overlap (random
sequential addition) at area fraction ``c = pi R^2 N_p / w^2`` (29); lattice sites
inside a disk (plus a margin) are removed.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from .box import Box
from .rigid import RigidBodies, disk_members
from .scene import SceneError
from .state import FLUID, PROPPANT, WALL, ParticleState


@dataclass
class Channel:
    """A built channel: particles, rigid bodies and the numbers the analysis needs."""

    state: ParticleState
    box: Box
    bodies: RigidBodies | None
    w: float
    n_side: int
    spacing: float
    member_spacing: float
    radius: float
    n_fluid: int
    n_proppant: int
    concentration: float
    rho_f: float
    rho_s: float
    m_p: float

    @property
    def y_bounds(self):
        """Mobile particles must stay strictly between the inner wall rows."""
        return (-0.5 * self.spacing, self.w + 0.5 * self.spacing)


#: sweeps of the overlap removal of :func:`push_apart` before it gives up
PUSH_SWEEPS = 20000


def _max_disks(radius, w, gap, wall_gap) -> int:
    """An upper bound on the disks of diameter ``2 radius + gap`` that fit (hexagonal packing of the
    centres' strip, widened by one diameter for the disks at its edges)."""
    d = 2 * radius + gap
    return int(w * (w - 2 * (radius + wall_gap) + d) / (0.5 * np.sqrt(3.0) * d * d))


def push_apart(centres: np.ndarray, radius: float, w: float, gap: float, wall_gap: float,
               rng: np.random.Generator) -> np.ndarray:
    """Remove the overlaps of disk centres by repeated pairwise pushes (periodic in x, walls in y).

    Every sweep finds the pairs closer than ``d = 2 radius + gap`` (cKDTree, minimum image in x) and
    moves both members of each apart along their separation by 0.6 of half the overlap (under-relaxed
    Jacobi: a disk pressed from several sides does not overshoot), then clips the centres to
    ``[radius + wall_gap, w - radius - wall_gap]``.  Converges well below random close packing
    (measured: c = 0.5 at R/w = 1/20 with the 0.5 a gaps in a few hundred sweeps).  Raises
    :class:`SceneError` after :data:`PUSH_SWEEPS` sweeps.
    """
    from scipy.spatial import cKDTree
    lo, hi = radius + wall_gap, w - radius - wall_gap
    d = 2 * radius + gap
    pos = np.array(centres, float)
    n = len(pos)
    for _ in range(PUSH_SWEEPS):
        tree = cKDTree(np.column_stack([pos[:, 0] % w, pos[:, 1]]), boxsize=[w, 1e9])
        p = tree.query_pairs(d * (1 - 1e-9), output_type="ndarray")
        if not len(p):
            pos[:, 0] %= w
            return pos
        sep = pos[p[:, 0]] - pos[p[:, 1]]
        sep[:, 0] -= w * np.rint(sep[:, 0] / w)
        r = np.hypot(sep[:, 0], sep[:, 1])
        zero = r < 1e-12 * d
        if zero.any():                    # coincident centres: a random direction
            phi = rng.uniform(0, 2 * np.pi, zero.sum())
            sep[zero] = np.column_stack([np.cos(phi), np.sin(phi)])
            r[zero] = 1.0
        step = 0.3 * (d - r + 1e-6 * d) / r
        for k in range(2):
            move = np.bincount(p[:, 0], step * sep[:, k], n) - np.bincount(p[:, 1], step * sep[:, k], n)
            pos[:, k] += move
        pos[:, 0] %= w
        np.clip(pos[:, 1], lo, hi, out=pos[:, 1])
    c = np.pi * radius ** 2 * n / w ** 2
    raise SceneError("concentration", c, f"a concentration the overlap removal reaches in {PUSH_SWEEPS} sweeps "
                     f"(it did not separate {len(p)} pairs of {n} disks); lower the concentration or the radius")


def place_disks(n: int, radius: float, w: float, gap: float, wall_gap: float, rng: np.random.Generator,
                max_attempts: int = 20000) -> np.ndarray:
    """Place ``n`` disks (periodic in x, walls in y) without overlap.

    Centres are at least ``2 radius + gap`` apart (minimum image in x) and at least
    ``radius + wall_gap`` from each wall.  Random sequential addition while it finds room (within
    ``max_attempts`` candidates per disk); past the point where it jams (c ~ 0.3-0.4 with the gaps,
    RSA's limit is near 0.55 in 2D and approached ever more slowly), the remaining disks are put at
    random and all are separated by :func:`push_apart`.  Raises :class:`SceneError` at once if
    ``n`` exceeds what a hexagonal packing could hold, and if the overlap removal does not converge.
    """
    lo, hi = radius + wall_gap, w - radius - wall_gap
    if n and hi <= lo:
        raise SceneError("radius_ratio", radius / w, "disks must fit between the walls")
    if n > _max_disks(radius, w, gap, wall_gap):
        c_max = np.pi * radius ** 2 * _max_disks(radius, w, gap, wall_gap) / w ** 2
        raise SceneError("concentration", np.pi * radius ** 2 * n / w ** 2,
                         f"at most c = {c_max:.3f} (a hexagonal packing of disks {gap:.3g} apart); "
                         "lower the concentration or the radius")
    centres = np.empty((0, 2))
    dmin2 = (2 * radius + gap) ** 2
    batch = 256
    for k in range(n):
        placed = False
        for _ in range(0, max_attempts, batch):
            cand = np.column_stack([rng.uniform(0, w, batch), rng.uniform(lo, hi, batch)])
            if len(centres):
                d = cand[:, None, :] - centres[None, :, :]
                d[..., 0] -= w * np.rint(d[..., 0] / w)
                ok = (np.einsum("ijk,ijk->ij", d, d) >= dmin2).all(axis=1)
            else:
                ok = np.ones(batch, bool)
            if ok.any():
                centres = np.vstack([centres, cand[np.argmax(ok)]])
                placed = True
                break
        if not placed:      # RSA jammed: the rest at random, then separate all
            rest = np.column_stack([rng.uniform(0, w, n - k), rng.uniform(lo, hi, n - k)])
            return push_apart(np.vstack([centres, rest]), radius, w, gap, wall_gap, rng)
    return centres


def _overlapping_pair(centres: np.ndarray, d: float, w: float, periodic_y: bool):
    """The first pair ``(i, j)`` of centres closer than ``d`` (minimum image in x, and in y when
    ``periodic_y``), or None.  Neighbour-based (cKDTree): memory grows with the disks, not their square."""
    y = centres[:, 1] % w if periodic_y else centres[:, 1] - centres[:, 1].min()
    tree = cKDTree(np.column_stack([centres[:, 0] % w, y]),
                   boxsize=[w, w if periodic_y else 2 * float(y.max()) + 2 * d + 1.0])
    pairs = tree.query_pairs(d * (1 + 1e-9), output_type="ndarray")
    if not len(pairs):
        return None
    sep = centres[pairs[:, 0]] - centres[pairs[:, 1]]
    sep[:, 0] -= w * np.rint(sep[:, 0] / w)
    if periodic_y:
        sep[:, 1] -= w * np.rint(sep[:, 1] / w)
    close = np.flatnonzero(np.hypot(sep[:, 0], sep[:, 1]) < d)
    return None if not len(close) else tuple(int(k) for k in sorted(pairs[close[0]]))


#: Smallest proppant radius over the member spacing a that still gives a two-ring multisphere disk (figure 1).
MIN_R_OVER_A = 1.5


def check_disk_radius(scene, w: float, a: float) -> None:
    """Refuse (:class:`SceneError`) a scene with disks of ``R = radius_ratio * w`` below
    :data:`MIN_R_OVER_A` member spacings ``a``: no two rings of members fit.  R/a grows as sqrt(N)."""
    if not (scene.concentration > 0 or scene.proppant):
        return
    R = scene.radius_ratio * w
    if R < MIN_R_OVER_A * a:
        n_min = int(np.ceil(scene.n_particles * (MIN_R_OVER_A * a / R) ** 2))
        raise SceneError("n_particles", scene.n_particles,
                         f"a multisphere disk of R = radius_ratio * w = {R:.4g} >= {MIN_R_OVER_A} a = "
                         f"{MIN_R_OVER_A * a:.4g} (two rings of members, figure 1; R/a = {R / a:.3g} here): at "
                         f"least {n_min} particles (R/a grows as sqrt N) or a larger radius_ratio")


def build_channel(*, n_particles: int, concentration: float, spacing: float, member_spacing: float,
                  mass: float, rng: np.random.Generator, radius_ratio: float = 0.05,
                  density_ratio: float = 2.0, proppant=None, exclusion: float | None = None,
                  displaced_gap: float | None = None, periodic_y: bool = False) -> Channel:
    """Build particles for a channel scene.

    Parameters
    ----------
    n_particles : int
        Lattice sites N; the lattice is ``n = round(sqrt(N))`` on a side.
    concentration : float
        Target area fraction c (29); the number of disks is ``round(c w^2 / (pi R^2))``.
    spacing : float
        Lattice spacing a0 of fluid and wall rows.
    member_spacing : float
        Spacing a of the multisphere members (figure 1).
    mass : float
        Fluid (and wall) particle mass m.
    radius_ratio, density_ratio : float
        R / w and rho_p / rho_f.
    proppant : sequence of (x, y), optional
        Explicit disk centres instead of random placement.
    exclusion : float, optional
        Lattice sites closer than this to a disk centre are removed (default ``R + 0.3 a``).
    displaced_gap : float, optional
        Instead of a fixed cut: remove exactly ``round(n_p pi (R - displaced_gap)^2 / a0^2)`` sites,
        those nearest to a disk centre (the fluid an equilibrated disk of radius ``R - displaced_gap``
        displaces; the cut lies half-way between the last removed and the first kept site).  The count
        inside a fixed radius scatters by about a site per disk with the disk's lattice offset.
    periodic_y : bool
        Build a fully periodic box with no walls (for conservation tests).
    """
    n = int(round(np.sqrt(n_particles)))
    w = n * spacing
    R = radius_ratio * w
    rho_f = mass / spacing ** 2
    if proppant is not None:
        centres = np.asarray(proppant, float).reshape(-1, 2)
        if len(centres):
            if ((centres[:, 1] < R) | (centres[:, 1] > w - R)).any() and not periodic_y:
                raise SceneError("proppant", [list(c) for c in centres],
                                 f"centres at least R = {R:.4g} from both walls (0 <= y <= w = {w:.4g})")
            pair = _overlapping_pair(centres, 2 * R, w, periodic_y)
            if pair is not None:
                raise SceneError("proppant", [list(centres[k]) for k in pair],
                                 f"non-overlapping disks (centres at least 2R = {2 * R:.4g} apart)")
        centres[:, 0] %= w
    else:
        n_p = int(round(concentration * w ** 2 / (np.pi * R ** 2)))
        centres = place_disks(n_p, R, w, gap=0.5 * member_spacing, wall_gap=0.5 * member_spacing, rng=rng)
    n_p = len(centres)

    # fluid lattice
    g = (np.arange(n) + 0.5) * spacing
    gx, gy = np.meshgrid(g, g)
    fluid = np.column_stack([gx.ravel(), gy.ravel()])
    if n_p:
        excl = R + 0.3 * member_spacing if exclusion is None else exclusion
        size = [w, w if periodic_y else 1e9]
        tree = cKDTree(np.column_stack([centres[:, 0] % w, centres[:, 1] % w if periodic_y else centres[:, 1]]),
                       boxsize=size)
        dist, _ = tree.query(np.column_stack([fluid[:, 0], fluid[:, 1]]), k=1)
        if displaced_gap is not None:
            d = np.sort(dist)
            k = int(round(n_p * np.pi * (R - displaced_gap) ** 2 / spacing ** 2))
            k = min(max(k, 0), len(d) - 1)
            excl = float(0.5 * (d[k - 1] + d[k])) if k > 0 else float(0.5 * d[0])
        fluid = fluid[dist >= excl]
    n_f = len(fluid)

    parts = [fluid]
    kinds = [np.full(n_f, FLUID)]
    masses = [np.full(n_f, mass)]
    bodies = None
    # Mass and moment of inertia (15) of the solid uniform disk, m_p = rho_p pi R^2 and 1/2 m_p R^2:
    # the members only discretise the disk's surface for the contact forces.  Summing the members'
    # own point masses instead would give 0.76-1.22 of 1/2 m_p R^2 depending on R/a (0.875 at R/a = 2),
    # a property of the discretisation, not of the proppant grain.
    m_p = density_ratio * rho_f * np.pi * R ** 2
    body = [np.full(sum(len(p) for p in parts), -1)]
    if n_p:
        offs = disk_members(R, member_spacing)
        k = len(offs)
        start = sum(len(p) for p in parts)
        members = start + np.arange(n_p * k)
        owner = np.repeat(np.arange(n_p), k)
        bodies = RigidBodies(members=members, owner=owner, offsets=np.tile(offs, (n_p, 1)),
                             pos=centres.copy(), vel=np.zeros((n_p, 2)), angle=np.zeros(n_p),
                             omega=np.zeros(n_p), mass=np.full(n_p, m_p),
                             inertia=np.full(n_p, 0.5 * m_p * R ** 2), radius=np.full(n_p, R))
        parts.append(np.zeros((n_p * k, 2)))
        kinds.append(np.full(n_p * k, PROPPANT))
        masses.append(np.full(n_p * k, m_p / k))
        body.append(owner)
    if not periodic_y:  # walls last, so fluid and members form one contiguous mobile block
        rows = np.concatenate([-0.5 - np.arange(2), n + 0.5 + np.arange(2)]) * spacing
        wx, wy = np.meshgrid(g, rows)
        walls = np.column_stack([wx.ravel(), wy.ravel()])
        parts.append(walls)
        kinds.append(np.full(len(walls), WALL))
        masses.append(np.full(len(walls), mass))
        body.append(np.full(len(walls), -1))
    x = np.concatenate(parts)
    state = ParticleState(x=x, v=np.zeros_like(x), m=np.concatenate(masses), kind=np.concatenate(kinds),
                          body=np.concatenate(body))
    if periodic_y:
        box = Box(lx=w, y_lo=0.0, y_hi=w, periodic_y=True)
    else:
        box = Box(lx=w, y_lo=-2.0 * spacing, y_hi=w + 2.0 * spacing)
    if bodies is not None:
        bodies.place(state, box)
    rho_s = (mass * n_f + m_p * n_p) / w ** 2
    return Channel(state=state, box=box, bodies=bodies, w=w, n_side=n, spacing=spacing,
                   member_spacing=member_spacing, radius=R, n_fluid=n_f, n_proppant=n_p,
                   concentration=np.pi * R ** 2 * n_p / w ** 2, rho_f=rho_f, rho_s=rho_s, m_p=m_p)


def poiseuille_velocity(y: np.ndarray, w: float, v_max: float, n: float = 1.0) -> np.ndarray:
    """Eq. (9) in channel coordinates ``0 <= y <= w``: ``v_max (1 - |2y/w - 1|^((n + 1)/n))``
    (the parabola for n = 1)."""
    eta = np.abs(2.0 * np.asarray(y) / w - 1.0)
    return v_max * np.clip(1.0 - eta ** ((n + 1.0) / n), 0.0, None)


def set_flow_profile(ch: Channel, v_max: float, n: float = 1.0) -> None:
    """Give fluid and bodies the stream velocity of (9) (behaviour index n); bodies also get the
    local vorticity ``omega = -1/2 dv/dy``.  Thermal velocities are added by the method."""
    st = ch.state
    fl = st.kind == FLUID
    st.v[fl, 0] += poiseuille_velocity(st.x[fl, 1], ch.w, v_max, n)
    if ch.bodies is not None:
        b = ch.bodies
        y = b.pos[:, 1]
        b.vel[:, 0] += poiseuille_velocity(y, ch.w, v_max, n)
        eta = 2.0 * y / ch.w - 1.0
        b.omega += 0.5 * v_max * (n + 1.0) / n * np.sign(eta) * np.abs(eta) ** (1.0 / n) * 2.0 / ch.w
        b.place(st, ch.box)
