"""The Stokes oracle: steady creeping flow of the channel scene's disks, on a grid that shares nothing
with the particle methods.

Size: one module on purpose. The solver is one idea, layout -> grid -> operators -> solve ->
extrapolation, whose pieces share one grid convention (staggered cells, area fractions); split, each
piece would import the private geometry of the others.

The problem is the paper's channel (section 4) without particles: a periodic channel of length L,
no-slip walls at ``y = 0`` and ``y = w`` (the planes refsim's ``w`` of (12) names), a body force g
along x on every unit of mass, and N_p rigid disks of radius R and density ``rho_p = r rho_f`` (30)
that feel ``m_p g`` (15).  In steady Stokes flow

    div(2 mu D(u)) - grad p + rho(x) g e_x = 0,   div u = 0,

and a free disk moves rigidly with the U, Omega at which the force and torque on it vanish.  The
answer is refsim's: ``v_av`` the mass-weighted centre-of-mass velocity, ``mu_eff = f_p w^2 / (12 v_av)``
(12) with ``f_p = rho_s g`` (33), and ``mu_rel = mu_eff(c) / mu_eff(0)``.  Stokes flow is linear, so
``mu_rel`` depends on the geometry and on r only, not on g or mu_f (both are 1 here).

Discretisation (argued in ``docs/theory.md``, "The Stokes oracle"):

* a **stream function** psi on the nodes of a uniform periodic grid, ``u = dpsi/dy``, ``v = -dpsi/dx``:
  the discrete velocities sit where a staggered (MAC) grid puts them and are divergence-free by
  construction, so there is no pressure and no saddle point.  ``psi = 0`` on the lower wall and
  ``psi = Q`` (the flux per unit depth, an unknown) on the upper one; no slip by the mirror ghost.
* **rigid disks**: on the nodes inside a disk psi is the disk's rigid motion, four unknowns per disk
  (psi_0, U, V, Omega; a held disk only psi_0).  Force and torque balance need no constraint: they
  are what the minimum of the energy below means for those unknowns.
* **cut cells**: a cell or node cut by a disk boundary gets its area fraction phi (sub-sampled) and
  the viscosity the **harmonic** mean of mu_f and ``1e4 mu_f`` by phi (``averaging="arithmetic"``
  is the other choice: it converges from above, the harmonic from below, so the pair brackets the
  answer).  The error is first order in h; :func:`mu_rel` fits ``q0 + A h`` over six levels.

The discrete equations are the minimum of the dissipation functional
``E(psi) = 1/2 int 2 mu D:D - int rho g u`` (symmetric positive definite), solved directly (SuperLU).
"""
from __future__ import annotations

import csv
import json
import math
import resource
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as sla
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from .channel import place_disks
from .checkpoint import read as read_checkpoint
from .registry import get_method, make_scene
from .runner import build_checked, load_checkpoint
from .scene import SceneError, saved_scene
from .storage import CHECKPOINT, read_json

#: viscosity of the disks over the fluid's (the issue's >= 1e4; 1e6 changes mu_rel by < 1e-4)
VISCOSITY_RATIO = 1e4
#: sub-samples per side of a grid cell cut by a disk boundary (area fractions to 1/SUBSAMPLE^2)
SUBSAMPLE = 8
#: the mesh levels of :func:`mu_rel`, in grid cells per disk radius R / h (a c = 0.3 layout of
#: R = w/20 in about 40 CPU-s and 1.5 GB)
LEVELS = (12, 16, 20, 24, 32, 40)
#: cheaper levels for many layouts (figure 6's band): about 10 CPU-s a layout at R = w/20
QUICK_LEVELS = (12, 16, 20, 24)
#: a layout of more disks than this is refused before any work
MAX_DISKS = 20000
#: unknowns of one solve above which :func:`solve` refuses (memory: ~2.5 kB per unknown in the LU)
MAX_UNKNOWNS = 1_200_000
#: bytes of a layout CSV above which it is refused before it is read
MAX_CSV_BYTES = 16 * 2 ** 20
AVERAGINGS = ("harmonic", "arithmetic")


# ----------------------------------------------------------------------------------------- layout
@dataclass(frozen=True)
class Layout:
    """Disks in the channel: ``centres`` (n, 2) with ``0 <= x < length`` and ``R <= y <= w - R``,
    radius R, channel width w (walls at y = 0 and y = w), length L (periodic in x), and the disks'
    density over the fluid's (30)."""

    centres: np.ndarray
    radius: float
    width: float
    length: float
    density_ratio: float = 2.0
    #: a run's layout may hold disks that overlap (a particle method's disks can press into each other
    #: by a fraction of a member spacing); they are solved as one rigid body (:func:`clusters`).  A
    #: layout a user writes is refused instead.
    overlaps_allowed: bool = False
    #: what :func:`layout_from_run` changed to make a run's disks a layout the oracle solves
    note: str = field(default="", compare=False)

    def __post_init__(self):
        c = np.asarray(self.centres, float).reshape(-1, 2)
        object.__setattr__(self, "centres", c)
        check_layout(self)

    @property
    def concentration(self) -> float:
        """Area fraction c = N_p pi R^2 / (w L) (29)."""
        return len(self.centres) * math.pi * self.radius ** 2 / (self.width * self.length)

    def mirrored(self) -> "Layout":
        """The layout reflected about the mid-plane y = w/2."""
        c = self.centres.copy()
        c[:, 1] = self.width - c[:, 1]
        return Layout(c, self.radius, self.width, self.length, self.density_ratio, self.overlaps_allowed, self.note)

    def shifted(self, dx: float) -> "Layout":
        """The layout moved by dx along the periodic x."""
        c = self.centres.copy()
        c[:, 0] = (c[:, 0] + dx) % self.length
        return Layout(c, self.radius, self.width, self.length, self.density_ratio, self.overlaps_allowed, self.note)


def _finite_positive(name, v):
    try:
        x = float(v)
    except (TypeError, ValueError):
        raise SceneError(name, v, "a finite number > 0") from None
    if not math.isfinite(x) or x <= 0:
        raise SceneError(name, v, "a finite number > 0")
    return x


def check_layout(lay: Layout) -> None:
    """Raise :class:`SceneError` (naming the field) for a layout the oracle cannot solve: non-finite
    or non-positive sizes, NaN centres, too many disks, a disk through a wall or overlapping another
    (minimum image in x)."""
    R = _finite_positive("radius", lay.radius)
    w = _finite_positive("width", lay.width)
    L = _finite_positive("length", lay.length)
    _finite_positive("density_ratio", lay.density_ratio)
    c = lay.centres
    if len(c) > MAX_DISKS:
        raise SceneError("layout", f"{len(c)} disks", f"at most {MAX_DISKS} disks")
    if 2 * R >= w:
        raise SceneError("radius", R, f"a disk that fits between the walls (2R < w = {w:.6g})")
    if not np.isfinite(c).all():
        raise SceneError("layout", "a NaN or infinite centre", "finite disk centres")
    if len(c) > _packing_bound(R, w, L):
        raise SceneError("layout", f"{len(c)} disks", f"at most {_packing_bound(R, w, L)} disks of R = {R:.6g} "
                         f"(a hexagonal packing in {L:.6g} x {w:.6g})")
    bad = np.flatnonzero((c[:, 1] < R) | (c[:, 1] > w - R))
    if len(bad):
        k = int(bad[0])
        raise SceneError("layout", f"disk {k} at y = {c[k, 1]:.6g}",
                         f"centres at least R = {R:.6g} from both walls (R <= y <= w - R = {w - R:.6g})")
    pair = None if lay.overlaps_allowed else _overlap(c, R, L)
    if pair is not None:
        i, j = pair
        raise SceneError("layout", f"disks {i} and {j} overlap", f"centres at least 2R = {2 * R:.6g} apart "
                         "(minimum image in x)")


def _packing_bound(R, w, L) -> int:
    """More disks of radius R than a hexagonal packing puts in L x w."""
    return int(L * w / (0.5 * math.sqrt(3.0) * (2 * R) ** 2)) + 1


def _pairs_within(c, reach, L) -> np.ndarray:
    """The pairs (i < j) of centres ``c`` closer than ``reach`` (minimum image along the periodic x)."""
    if len(c) < 2:
        return np.zeros((0, 2), int)
    tree = cKDTree(np.column_stack([c[:, 0] % L, c[:, 1] - c[:, 1].min()]),
                   boxsize=[L, float(np.ptp(c[:, 1])) + 2 * reach + 1.0])
    return tree.query_pairs(reach * (1 - 1e-12), output_type="ndarray")


def _overlap(c, R, L):
    p = _pairs_within(c, 2 * R, L)
    return None if not len(p) else (int(p[0, 0]), int(p[0, 1]))


def read_layout_csv(path, *, width, length, radius, density_ratio=2.0) -> Layout:
    """A :class:`Layout` from a CSV of disk centres with header ``x,y`` (one disk a line).  Refused with
    :class:`SceneError` before it is read whole: a missing, non-regular or oversized file, a wrong
    header, a non-number, an empty file."""
    p = Path(path)
    if not p.is_file():
        raise SceneError("layout", str(path), "an existing regular file (a CSV with header x,y)")
    if p.stat().st_size > MAX_CSV_BYTES:
        raise SceneError("layout", str(path), f"a CSV of at most {MAX_CSV_BYTES // 2 ** 20} MB")
    if p.stat().st_size == 0:
        raise SceneError("layout", str(path), "a CSV with header x,y and one disk centre a line (the file is empty)")
    rows = []
    with open(p, newline="") as fh:
        reader = csv.reader(fh)
        header = next(reader, None)
        if header is None or [h.strip().lower() for h in header] != ["x", "y"]:
            raise SceneError("layout", str(path), f"a CSV whose first line is the header x,y (got {header!r})")
        for k, row in enumerate(reader, start=2):
            if not row or all(not s.strip() for s in row):
                continue
            if len(row) != 2:
                raise SceneError("layout", f"{path}, line {k}", "two numbers x,y")
            try:
                rows.append((float(row[0]), float(row[1])))
            except ValueError:
                raise SceneError("layout", f"{path}, line {k}: {','.join(row)!r}", "two numbers x,y") from None
            if len(rows) > MAX_DISKS:
                raise SceneError("layout", str(path), f"at most {MAX_DISKS} disks")
    return Layout(np.array(rows, float).reshape(-1, 2), radius=_finite_positive("radius", radius),
                  width=_finite_positive("width", width), length=_finite_positive("length", length),
                  density_ratio=_finite_positive("density_ratio", density_ratio))


def write_layout_csv(lay: Layout, path) -> None:
    """Write the disk centres as the CSV :func:`read_layout_csv` reads (header ``x,y``)."""
    np.savetxt(path, lay.centres, delimiter=",", header="x,y", comments="", fmt="%.17g")


# ------------------------------------------------------------------------------------------- grid
@dataclass(frozen=True)
class Grid:
    """A uniform grid of ``nx`` x ``ny`` cells over ``[0, L) x [0, w]``: psi on the nodes
    ``(i hx, j hy)``, u on ``(i hx, (j + 1/2) hy)``, v on ``((i + 1/2) hx, j hy)`` (MAC positions)."""

    nx: int
    ny: int
    length: float
    width: float

    @property
    def hx(self) -> float:
        return self.length / self.nx

    @property
    def hy(self) -> float:
        return self.width / self.ny

    @property
    def unknowns(self) -> int:
        return self.nx * (self.ny - 1) + 1


def grid_for(lay: Layout, cells_per_radius: float) -> Grid:
    """The grid of about ``cells_per_radius`` cells per disk radius across w, nearly square cells."""
    ny = max(4, int(round(cells_per_radius * lay.width / lay.radius)))
    nx = max(1, int(round(lay.length / (lay.width / ny))))
    return Grid(nx, ny, lay.length, lay.width)


def _periodic_difference(n):
    """(n x n) forward difference ``d[i] = a[i + 1] - a[i]`` with wrap (zero for n = 1)."""
    i = np.arange(n)
    return sp.csr_matrix((np.r_[-np.ones(n), np.ones(n)], (np.r_[i, i], np.r_[i, (i + 1) % n])), shape=(n, n))


def _operators(g: Grid):
    """``C``: unknowns (psi on interior nodes row by row, then Q) -> velocities ``[u; v]``;
    ``Gc``: velocities -> D_xx at the cell centres; ``Gn``: velocities -> D_xy at the nodes (walls by
    the mirror ghost ``u(-hy/2) = -u(hy/2)``, i.e. no slip); ``Wn``: the nodes' areas (half at a wall)."""
    nx, ny, hx, hy = g.nx, g.ny, g.hx, g.hy
    n_in = nx * (ny - 1)
    node = np.arange(nx * (ny + 1)).reshape(ny + 1, nx)
    # full psi (rows j = 0..ny) from the unknowns: interior rows, and psi = Q on the upper wall
    P = sp.csr_matrix((np.ones(n_in + nx), (np.r_[node[1:ny].ravel(), node[ny]], np.r_[np.arange(n_in),
                       np.full(nx, n_in)])), shape=(nx * (ny + 1), n_in + 1))
    Ix, Dx = sp.identity(nx, format="csr"), _periodic_difference(nx)
    Dy = sp.diags([-np.ones(ny), np.ones(ny)], [0, 1], shape=(ny, ny + 1))
    Cu = sp.kron(Dy, Ix) / hy                                  # u = dpsi/dy at (i, j + 1/2)
    Cv = -sp.kron(sp.identity(ny + 1, format="csr")[1:ny], Dx) / hx   # v = -dpsi/dx at (i + 1/2, j), inner rows
    C = (sp.vstack([Cu, Cv]) @ P).tocsr()
    n_u, n_v = Cu.shape[0], Cv.shape[0]
    Gc = sp.hstack([sp.kron(sp.identity(ny), Dx) / hx, sp.csr_matrix((nx * ny, n_v))]).tocsr()
    # du/dy at the nodes: interior rows central, wall rows 2 u / hy by the mirror ghost
    rows = np.r_[np.arange(1, ny), np.arange(1, ny), 0, ny]
    cols = np.r_[np.arange(1, ny), np.arange(0, ny - 1), 0, ny - 1]
    vals = np.r_[np.ones(ny - 1), -np.ones(ny - 1), 2.0, -2.0]
    Dyn = sp.csr_matrix((vals, (rows, cols)), shape=(ny + 1, ny))
    Uy = sp.kron(Dyn, Ix) / hy
    # dv/dx at the nodes: v[i + 1/2] - v[i - 1/2]; v = 0 on the walls
    Vx = sp.kron(sp.identity(ny + 1, format="csr")[:, 1:ny], -Dx.T) / hx
    Gn = (0.5 * sp.hstack([Uy, Vx])).tocsr()
    Wn = np.full((ny + 1, nx), hx * hy)
    Wn[0] *= 0.5
    Wn[ny] *= 0.5
    return C, Gc, Gn, Wn.ravel(), n_u, n_v


def _fractions(lay: Layout, xs, ys, hx, hy, sub=SUBSAMPLE, R=None):
    """Area fraction phi of each ``hx x hy`` square centred on ``(xs[i], ys[j])`` inside a disk, and the
    disk it belongs to (-1 for none; a square cut by two disks is the nearer's).  Squares wholly
    inside or outside are classified by their corners; cut ones are sub-sampled ``sub x sub``."""
    ny_, nx_ = len(ys), len(xs)
    phi = np.zeros((ny_, nx_))
    owner = np.full((ny_, nx_), -1)
    if not len(lay.centres):
        return phi, owner
    R, L = (lay.radius if R is None else R), lay.length
    x0, y0 = xs[0], ys[0]
    ri, rj = int(math.ceil(R / hx)) + 2, int(math.ceil(R / hy)) + 2
    di, dj = np.meshgrid(np.arange(-ri, ri + 1), np.arange(-rj, rj + 1))
    di, dj = di.ravel(), dj.ravel()
    cx, cy = lay.centres[:, 0], lay.centres[:, 1]
    i0 = np.rint((cx - x0) / hx).astype(int)
    j0 = np.rint((cy - y0) / hy).astype(int)
    disk = np.repeat(np.arange(len(cx)), len(di))
    ii = (i0[:, None] + di[None, :]).ravel()
    jj = (j0[:, None] + dj[None, :]).ravel()
    keep = (jj >= 0) & (jj < ny_)
    disk, ii, jj = disk[keep], ii[keep], jj[keep]
    ex = x0 + ii * hx - cx[disk]                 # unwrapped: the square's offset from its disk
    ey = y0 + jj * hy - cy[disk]
    far = np.hypot(np.abs(ex) + 0.5 * hx, np.abs(ey) + 0.5 * hy)
    near = np.hypot(np.maximum(np.abs(ex) - 0.5 * hx, 0), np.maximum(np.abs(ey) - 0.5 * hy, 0))
    inside, cut = far <= R, (near < R) & (far > R)
    f = inside.astype(float)
    s = (np.arange(sub) + 0.5) / sub - 0.5
    sx, sy = np.meshgrid(s * hx, s * hy)
    k = np.flatnonzero(cut)
    f[k] = ((ex[k, None] + sx.ravel()) ** 2 + (ey[k, None] + sy.ravel()) ** 2 < R * R).mean(axis=1)
    hit = f > 0
    disk, ii, jj, f = disk[hit], ii[hit] % nx_, jj[hit], f[hit]
    np.add.at(phi, (jj, ii), f)        # disks do not overlap: fractions of one square add
    order = np.argsort(f, kind="stable")    # the larger fraction owns a square shared by two disks
    owner[jj[order], ii[order]] = disk[order]
    return np.minimum(phi, 1.0), owner


@dataclass
class Flow:
    """One solve: the flux ``q`` (per unit depth), ``v_av`` (mass-weighted centre-of-mass velocity),
    ``mu_eff`` (12), the disks' ``U`` (n, 2) and ``omega`` (n,), the fields ``u`` (ny, nx) on the
    u-faces and ``v`` (ny - 1, nx) on the inner v-faces, and the grid."""

    grid: Grid
    q: float
    v_av: float
    mu_eff: float
    f_p: float
    U: np.ndarray
    omega: np.ndarray
    u: np.ndarray
    v: np.ndarray
    averaging: str
    fixed: bool


def solve(lay: Layout, grid: Grid | float, *, fixed: bool = False, averaging: str = "harmonic",
          viscosity_ratio: float = VISCOSITY_RATIO, bond_gap: float | None = None,
          radius_offset: float = 0.0) -> Flow:
    """Solve steady Stokes flow of ``lay`` on ``grid`` (a :class:`Grid`, or cells per disk radius).

    mu_f = rho_f = g = 1.  The stream function on the nodes inside a disk is its rigid motion (see
    :func:`_rigid_map`): free disks move with the U, Omega that minimise the dissipation (force- and
    torque-free), ``fixed`` ones are held at rest (the body force then acts on the fluid only).
    ``averaging``: the viscosity of a cell cut by a disk boundary, ``"harmonic"`` or ``"arithmetic"``
    of ``mu_f`` and ``viscosity_ratio mu_f`` by its area fraction.

    Two experiments on what a particle method's disks are (not the paper's problem; both off by
    default): ``bond_gap``, disks whose surfaces are closer than it move as one rigid body
    (:func:`clusters`: a gap no fluid can enter); ``radius_offset`` delta, the disks' hydrodynamic
    radius is R + delta (their mass stays that of radius R; grown disks that overlap are one body).
    """
    if averaging not in AVERAGINGS:
        raise SceneError("averaging", averaging, " or ".join(AVERAGINGS))
    Rh = lay.radius + float(radius_offset)
    if not (math.isfinite(Rh) and 0 < Rh < 0.5 * lay.width):
        raise SceneError("radius_offset", radius_offset, "a hydrodynamic radius R + delta in (0, w/2)")
    labels = clusters(lay, bond_gap, radius_offset)
    g = grid if isinstance(grid, Grid) else grid_for(lay, grid)
    if g.unknowns > MAX_UNKNOWNS:
        raise SceneError("cells", f"{g.nx} x {g.ny}", f"at most {MAX_UNKNOWNS} unknowns (about 3 GB): fewer cells "
                         "per radius")
    C, Gc, Gn, Wn, n_u, n_v = _operators(g)
    hx, hy, nx, ny = g.hx, g.hy, g.nx, g.ny
    xn, yn = np.arange(nx) * hx, np.arange(ny + 1) * hy          # nodes
    xc, yc = xn + 0.5 * hx, yn[:-1] + 0.5 * hy                   # centres (also u's y, v's x)
    phi_c, _ = _fractions(lay, xc, yc, hx, hy, R=Rh)
    phi_n, _ = _fractions(lay, xn, yn, hx, hy, R=Rh)
    phi_u, _ = _fractions(lay, xn, yc, hx, hy)                     # the mass: radius R
    m = float(viscosity_ratio)
    mean = {"arithmetic": lambda p: (1 - p) + m * p, "harmonic": lambda p: 1.0 / ((1 - p) + p / m)}[averaging]
    mu_c, mu_n = mean(phi_c.ravel()), mean(phi_n.ravel())
    r = lay.density_ratio
    rho_u = 1.0 - phi_u.ravel() if fixed else 1.0 + (r - 1.0) * phi_u.ravel()   # held disks: no body force
    area = hx * hy
    K = Gc.T @ sp.diags(4.0 * mu_c * area) @ Gc + Gn.T @ sp.diags(4.0 * mu_n * Wn) @ Gn
    T, off = _rigid_map(lay, g, fixed, Rh, labels)
    CT = (C @ T).tocsr()
    A = (CT.T @ K @ CT).tocsc()
    b = CT.T @ np.r_[rho_u * area, np.zeros(n_v)]                 # f = rho g on the u-faces
    z = sla.splu(A, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                 options=dict(SymmetricMode=True)).solve(b)
    vel = CT @ z
    u, v = vel[:n_u].reshape(ny, nx), vel[n_u:].reshape(ny - 1, nx)
    mass = rho_u.sum() * area
    v_av = float(rho_u @ vel[:n_u] * area / mass)
    f_p = mass / (lay.length * lay.width)                         # rho_s g (33), discrete
    n_d = len(lay.centres)
    n_b = int(labels.max()) + 1 if n_d else 0
    if fixed:
        U, omega = np.zeros((n_d, 2)), np.zeros(n_d)
    else:
        rig = z[len(z) - 4 * n_b:].reshape(n_b, 4)[labels] if n_d else np.zeros((0, 4))
        omega = rig[:, 3].copy()                                   # each disk: its body's motion at its centre
        U = np.column_stack([rig[:, 1] - omega * off[:, 1], rig[:, 2] + omega * off[:, 0]])
    q = float((T @ z)[nx * (ny - 1)])
    return Flow(grid=g, q=q, v_av=v_av, mu_eff=f_p * lay.width ** 2 / (12.0 * v_av), f_p=f_p,
                U=U, omega=omega, u=u, v=v, averaging=averaging, fixed=fixed)


def clusters(lay: Layout, bond_gap: float | None = None, radius_offset: float = 0.0) -> np.ndarray:
    """Rigid-body label of each disk: disks that overlap (at radius R + ``radius_offset``) are one
    body, and with ``bond_gap`` so are disks whose surfaces are closer than it (connected groups,
    minimum image in x); every other disk is its own body."""
    n = len(lay.centres)
    if bond_gap is not None:
        gap = float(bond_gap)
        if not math.isfinite(gap) or gap < 0:
            raise SceneError("bond_gap", bond_gap, "a gap >= 0 between disk surfaces")
    delta = float(radius_offset)
    if not (math.isfinite(delta) and 0 < lay.radius + delta < 0.5 * lay.width):
        raise SceneError("radius_offset", radius_offset, "a hydrodynamic radius R + delta in (0, w/2)")
    reach = max(2 * (lay.radius + delta), 2 * lay.radius + (0.0 if bond_gap is None else float(bond_gap)))
    p = _pairs_within(lay.centres, reach, lay.length)
    if not len(p):
        return np.arange(n)
    g = sp.csr_matrix((np.ones(len(p)), (p[:, 0], p[:, 1])), shape=(n, n))
    return connected_components(g, directed=False)[1]


def _rigid_map(lay: Layout, g: Grid, fixed: bool, R: float, labels: np.ndarray):
    """The matrix T from the reduced unknowns to the stream function's (interior nodes, then Q), and
    each disk's offset from its body's reference point (the centre of the body's first disk).

    An interior node closer than R to a disk centre carries the rigid motion of the disk's body:
    with ``u = U - Omega (y - y_r)``, ``v = V + Omega (x - x_r)`` (u = dpsi/dy, v = -dpsi/dx),
    ``psi = psi_0 + U (y - y_r) - V (x - x_r) - Omega ((x - x_r)^2 + (y - y_r)^2) / 2``: four unknowns
    per body (psi_0, U, V, Omega), only psi_0 for a held one.  The discrete velocities and strain
    rates of a quadratic psi are exact, so a cell or node whose stencil lies in one body has no
    strain: the disk is rigid whatever its viscosity, and the inclusion's viscosity enters only
    through the cut cells (which keeps the system's condition number that of the fluid's).
    The other interior nodes and Q keep their own unknowns; the rigid ones come last."""
    nx, ny, hx, hy = g.nx, g.ny, g.hx, g.hy
    n_in = nx * (ny - 1)
    n_d = len(lay.centres)
    L = lay.length
    owner = np.full(n_in, -1)
    off = np.zeros((n_d, 2))
    n_b = int(labels.max()) + 1 if n_d else 0
    if n_d:
        jj, ii = np.divmod(np.arange(n_in), nx)
        px, py = ii * hx, (jj + 1) * hy
        tree = cKDTree(np.column_stack([lay.centres[:, 0] % L, lay.centres[:, 1]]),
                       boxsize=[L, lay.width + 4 * R + 1.0])
        dist, k = tree.query(np.column_stack([px, py]), k=1, distance_upper_bound=R)
        inside = dist < R
        owner[inside] = k[inside]
        first = np.full(n_b, n_d)
        np.minimum.at(first, labels, np.arange(n_d))
        off = lay.centres - lay.centres[first[labels]]
        off[:, 0] -= L * np.rint(off[:, 0] / L)
    free = np.flatnonzero(owner < 0)
    n_free = len(free) + 1                                        # the free nodes and Q
    rows = [free, np.array([n_in])]
    cols = [np.arange(len(free)), np.array([len(free)])]
    vals = [np.ones(len(free)), np.ones(1)]
    rig = np.flatnonzero(owner >= 0)
    per = 1 if fixed else 4
    if len(rig):
        d = owner[rig]
        jj, ii = np.divmod(rig, nx)
        dx = ii * hx - lay.centres[d, 0]
        dx -= L * np.rint(dx / L)                                  # minimum image along the periodic x
        dx += off[d, 0]                                            # from the body's reference point
        dy = (jj + 1) * hy - lay.centres[d, 1] + off[d, 1]
        coef = [np.ones(len(rig))] if fixed else [np.ones(len(rig)), dy, -dx, -0.5 * (dx * dx + dy * dy)]
        for k, cf in enumerate(coef):
            rows.append(rig)
            cols.append(n_free + per * labels[d] + k)
            vals.append(cf)
    # a disk that holds no node (R < h) would leave its columns empty: refuse rather than solve a singular system
    if n_d and (not len(rig) or np.bincount(owner[rig], minlength=n_d).min() == 0):
        raise SceneError("cells", f"{nx} x {ny}", "a grid with at least one node inside every disk: more cells "
                         "per radius")
    shape = (n_in + 1, n_free + per * n_b)
    T = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=shape)
    return T, off


def reference_mu_eff(lay: Layout, grid: Grid) -> float:
    """mu_eff of the same channel without disks on the same cells across w (the c = 0 reference of
    mu_rel: its O(h^2) wall error cancels in the ratio).  The flow is x-invariant: one column suffices."""
    empty = Layout(np.zeros((0, 2)), lay.radius, lay.width, grid.hx, lay.density_ratio)
    return solve(empty, Grid(1, grid.ny, grid.hx, lay.width)).mu_eff


# ----------------------------------------------------------------------------------- extrapolation
@dataclass
class OracleResult:
    """``mu_rel`` extrapolated in the mesh (:func:`extrapolate` over ``levels``, harmonic averaging)
    and ``error``, the size of the extrapolation's correction to the finest level (the harmonic
    sequence rises toward the limit: the finest level is a lower bound, the extrapolation is the
    estimate, their distance its error); ``scatter`` the fit's rms residual; ``upper`` the arithmetic
    averaging on the finest grid when asked for (it converges from above: an upper bound), else NaN;
    ``levels`` the per-level table (cells per radius, h, nx, ny, mu_rel, flux); ``flow`` the finest solve."""

    mu_rel: float
    error: float
    scatter: float
    concentration: float
    n_disks: int
    fixed: bool
    density_ratio: float
    levels: list
    upper: float = float("nan")
    flow: Flow | None = field(repr=False, default=None)
    layout: Layout | None = field(repr=False, default=None)
    cpu_seconds: float = 0.0
    peak_rss_mb: float = 0.0

    def to_dict(self, *, fields: bool = False) -> dict:
        """A JSON-ready dict: the numbers, the disks' U and Omega, and with ``fields`` the velocity field."""
        d = {k: getattr(self, k) for k in ("mu_rel", "error", "scatter", "upper", "concentration", "n_disks", "fixed",
                                           "density_ratio", "levels", "cpu_seconds", "peak_rss_mb")}
        d["upper"] = None if not math.isfinite(self.upper) else self.upper
        d["error_definition"] = ("|extrapolated - finest level|: the fit mu_rel(h) = mu_rel + A h over the levels "
                                 "(harmonic averaging, which converges from below) moves the finest value by this")
        if self.layout is not None:
            lay = self.layout
            d.update(radius=lay.radius, width=lay.width, length=lay.length, centres=lay.centres.tolist())
        if self.flow is not None:
            fl = self.flow
            d.update(flux=fl.q, v_av=fl.v_av, mu_eff=fl.mu_eff, f_p=fl.f_p, grid=[fl.grid.nx, fl.grid.ny],
                     disk_velocity=fl.U.tolist(), disk_omega=fl.omega.tolist())
            if fields:
                d.update(u=fl.u.tolist(), v=fl.v.tolist())
        return d


def extrapolate(h, q):
    """Least-squares fit ``q(h) = q0 + A h`` over all levels (first order: the interface's, the cut
    cells' averaging): ``(q0, A, scatter)``, ``scatter`` the rms residual of the fit (the grid-phase
    noise of a disk boundary on a uniform grid, 0 for two levels)."""
    h, q = np.asarray(h, float), np.asarray(q, float)
    X = np.column_stack([np.ones_like(h), h])
    (q0, A), *_ = np.linalg.lstsq(X, q, rcond=None)
    res = q - X @ np.array([q0, A])
    scatter = float(np.sqrt((res ** 2).sum() / (len(h) - 2))) if len(h) > 2 else 0.0
    return float(q0), float(A), scatter


def level_mu_rel(lay: Layout, cells_per_radius: float, *, fixed: bool = False, **experiments):
    """mu_rel of ``lay`` on one mesh (``cells_per_radius`` cells per disk radius, harmonic averaging),
    against the c = 0 channel on the same cells: ``(row, flow, mu0)`` with ``row`` the level's table
    entry (cells per radius, h, nx, ny, mu_rel, flux).  Not extrapolated: a lower bound, and at
    R/h = 8 the cheap control variate of :func:`control_variate_mean`."""
    g = grid_for(lay, cells_per_radius)
    mu0 = reference_mu_eff(lay, g)
    flow = solve(lay, g, fixed=fixed, averaging="harmonic", **experiments)
    row = {"cells_per_radius": float(cells_per_radius), "h": g.hy, "nx": g.nx, "ny": g.ny,
           "mu_rel": flow.mu_eff / mu0, "flux": flow.q}
    return row, flow, mu0


def control_variate_mean(fine, paired, coarse) -> tuple[float, float]:
    """The mean of an expensive quantity over layouts from a few expensive and many cheap values:
    ``fine`` the extrapolated mu_rel of n layouts, ``paired`` the cheap (one coarse mesh) mu_rel of
    the same n layouts, ``coarse`` the cheap mu_rel of N >= n layouts, the n first.  The difference
    estimator  m = <coarse>_N + <fine - paired>_n  is unbiased for <fine> (each mean is), and when
    the cheap value tracks the fine one (correlation 0.998 at R/h = 8) its variance
        var(m) = s_c^2 / N + s_d^2 / n + 2 cov(c, d) / N
    (s_c over the N cheap values, s_d and cov over the n pairs; the last term because the n paired
    layouts are among the N) is far below s_f^2 / n.  Returns (m, its standard error)."""
    fine, paired, coarse = (np.asarray(v, dtype=float) for v in (fine, paired, coarse))
    n, N = len(fine), len(coarse)
    if len(paired) != n or n < 2 or N < n:
        raise ValueError(f"control_variate_mean: {n} fine, {len(paired)} paired and {N} coarse values "
                         "(need n >= 2 fine values, as many paired, and at least as many coarse)")
    if not np.array_equal(paired, coarse[:n]):
        raise ValueError("control_variate_mean: the paired values must be the first n of the coarse ones")
    d = fine - paired
    cov = float(np.cov(paired, d, ddof=1)[0, 1])
    var = coarse.var(ddof=1) / N + d.var(ddof=1) / n + 2.0 * cov / N
    return float(coarse.mean() + d.mean()), float(np.sqrt(max(var, 0.0)))


def mu_rel(lay: Layout, *, levels=LEVELS, fixed: bool = False, bracket: bool = False,
           progress=None, bond_gap: float | None = None, radius_offset: float = 0.0) -> OracleResult:
    """mu_rel of ``lay`` extrapolated in the mesh: a solve at each level of ``levels`` (cells per
    radius; the harmonic averaging, or the Brinkman drag of ``fixed`` disks), each against the c = 0
    channel on the same cells (:func:`reference_mu_eff`), extrapolated by :func:`extrapolate`.
    ``bracket``: one more solve, the arithmetic averaging on the finest grid (an upper bound).
    ``progress(k, n, text)`` is called after each solve; ``bond_gap`` and ``radius_offset`` are
    :func:`solve`'s experiments."""
    t0 = time.process_time()
    clusters(lay, bond_gap, radius_offset)          # bad experiment options refused before any solve
    exp = dict(bond_gap=bond_gap, radius_offset=radius_offset)
    levels = sorted(float(k) for k in levels)
    if len(levels) < 3 or min(levels) <= 0:
        raise SceneError("levels", levels, "at least three mesh levels > 0 (cells per disk radius)")
    n_solves = len(levels) + bool(bracket and not fixed)
    rows, flow = [], None
    for k in levels:
        row, flow, mu0 = level_mu_rel(lay, k, fixed=fixed, **exp)
        rows.append(row)
        if progress:
            progress(len(rows), n_solves, f"R/h = {k:g}: mu_rel {rows[-1]['mu_rel']:.5f}")
    value, _, scatter = extrapolate([r["h"] for r in rows], [r["mu_rel"] for r in rows])
    err = abs(value - rows[-1]["mu_rel"])
    upper = float("nan")
    if bracket and not fixed:
        upper = solve(lay, flow.grid, averaging="arithmetic", **exp).mu_eff / mu0
        if progress:
            progress(n_solves, n_solves, f"R/h = {levels[-1]:g}, arithmetic: {upper:.5f} (upper bound)")
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return OracleResult(mu_rel=float(value), error=float(err), scatter=scatter, concentration=lay.concentration,
                        n_disks=len(lay.centres), fixed=fixed, density_ratio=lay.density_ratio, levels=rows,
                        upper=upper, flow=flow, layout=lay, cpu_seconds=time.process_time() - t0, peak_rss_mb=rss)


# ------------------------------------------------------------------------------------ run layouts
def fresh_layout(concentration: float, seed: int, *, width: float = 60.0, radius_ratio: float = 0.05,
                 radius_over_a: float = 10.0, density_ratio: float = 2.0) -> Layout:
    """The disks refsim's generator places for a run of this concentration and seed, before any
    method's equilibration: :func:`refsim.channel.place_disks` with the gaps the runs use (half the
    member spacing a = R / radius_over_a), in the square box L = w, from ``default_rng(seed)``
    (a run's first draws)."""
    R = radius_ratio * width
    a = R / radius_over_a
    n = int(round(concentration * width * width / (math.pi * R * R)))
    c = place_disks(n, R, width, gap=0.5 * a, wall_gap=0.5 * a, rng=np.random.default_rng(seed))
    return Layout(c, R, width, width, density_ratio)


def band(path=None) -> list:
    """The committed oracle band of figure 6 (``refsim/data/oracle_band.json``: <mu_rel> over fresh
    layouts per concentration, with n, the standard error across layouts and how it was made), or
    [] when the file is absent."""
    p = Path(__file__).parent / "data" / "oracle_band.json" if path is None else Path(path)
    if not p.is_file():
        return []
    return json.loads(p.read_text())["points"]


# ------------------------------------------------------------------------------------ run layouts
def layout_from_run(run_dir, at: float | None = None) -> Layout:
    """The disks of a refsim run folder as a :class:`Layout`.

    ``at`` None or 0: the run's t = 0 layout, rebuilt from the scene in its ``result.json`` (or its
    checkpoint) by the run's own method, so after the method's placement and equilibration (the SPH
    build is cached).  ``at = t > 0``: the layout of the run's checkpoint, which must be at time t
    (to a time step).  Channel width w, length L and R are the run's."""
    d = Path(run_dir)
    if not d.is_dir():
        raise SceneError("run folder", str(run_dir), "an existing refsim run folder")
    res, ck = d / "result.json", d / CHECKPOINT
    if at not in (None, 0, 0.0):
        at = float(at)
        if not math.isfinite(at) or at < 0:
            raise SceneError("at", at, "a time >= 0")
        if not ck.is_file():
            raise SceneError("at", at, f"0 (the run's start) or the time of a checkpoint, and {d} has none")
        run = load_checkpoint(d)
        sim, sc = run.sim, run.scene
        if abs(sim.time - at) > 1.01 * sim.integrator.dt:
            raise SceneError("at", at, f"0 or {sim.time:.6g}, the time of the run's checkpoint")
    else:
        if res.is_file():
            doc = read_json(res)
            scene = doc.get("scene") if isinstance(doc, dict) else None
            if not isinstance(scene, dict):
                raise SceneError("run folder", str(res), "a result.json with its scene")
            sc = make_scene(**{k: v for k, v in saved_scene(scene).items() if v is not None})
        elif ck.is_file():
            sc = read_checkpoint(ck).scene
        else:
            raise SceneError("run folder", str(run_dir), "a folder with result.json or a checkpoint")
        method = get_method(sc.method)
        sim = build_checked(method, sc, np.random.default_rng(sc.seed))
    bodies = sim.bodies
    if bodies is None or not len(bodies.pos):
        w = float(sim.info.channel_width)
        return Layout(np.zeros((0, 2)), radius=float(sc.radius_ratio) * w, width=w, length=float(sim.box.lx),
                      density_ratio=float(sc.density_ratio))
    c = np.asarray(bodies.pos, float).copy()
    c[:, 0] %= sim.box.lx
    R, w = float(bodies.radius[0]), float(sim.info.channel_width)
    # a particle method's wall particles lie outside the planes of w (12), so a disk can reach past
    # them by a fraction of a spacing: such a disk is put touching the plane, and the note says so
    y = np.clip(c[:, 1], R, w - R)
    moved = np.abs(y - c[:, 1])
    note = (f"{int((moved > 0).sum())} disk(s) reached past a wall plane (by up to {moved.max():.3g}): moved to touch it"
            if moved.max() > 0 else "")
    c[:, 1] = y
    return Layout(c, radius=R, width=w, length=float(sim.box.lx), density_ratio=float(sc.density_ratio),
                  overlaps_allowed=True, note=note)
