"""The SPH force model of section 3.2: density (17), pressure and viscous term (19), core (20).

Size: one module on purpose. Density (17), pressure and viscous terms (19) and the core (20) share one
pass over the same pair arrays and the same kernel values; split, each would recompute or pass them.

One :class:`SPHForce` evaluates, on one set of pair arrays per step,

1. the density by summation (17), ``rho_i = sum_j m psi(r_ij)`` (self term included),
   with the Lucy kernel (18);
2. the values of the boundary particles (walls, and proppant members in ``members="boundary"``;
   see *Boundaries* below) and, with ``shear_correction``, the local shear factors
   (:meth:`SPHForce.shear_factors`);
3. the acceleration (17) with the Tait/Monaghan pressure and viscous term (19)::

       dv_i/dt = - sum_j m (p_i/rho_i^2 + p_j/rho_j^2 + S_ij) psi'(r_ij) e_ij
       p_i  = B ((rho_i / rho_0)^gamma - 1)
       S_ij = - 16 mu_i mu_j / (rho_i rho_j (mu_i + mu_j)) (v_ij . r_ij) / (r_ij^2 + eps a^2)

   with ``mu_i = nu rho_i``, so ``S_ij = -16 nu / (rho_i + rho_j) (v_ij . r_ij)/(r^2 + eps a^2)``.
   **Reading of the paper:** (19) writes ``mu_i = alpha a_cut v_s rho_i / 8`` and (32) gives
   ``beta / (a_cut v_s) = 0.23`` for a ``beta`` that appears nowhere else.  We read beta as the
   kinematic viscosity ``nu = mu_i / rho_i = 0.23 a_cut v_s`` (= 0.4225 at N = 4e4; i.e.
   ``alpha = 8 * 0.23``), which is what gives the paper's Re ~ 30 with its body force
   ``m g / f = 6e-5`` (the design card).  The factor 16 makes the continuum limit of the viscous
   term exactly ``nu laplacian(v)`` in 2D (plus a bulk part ``2 nu grad div v``);
4. the purely repulsive core potential (20) between fluid particles,
   ``Phi(r) = f a_core / 4 (1 - r^2/a_core^2)^4``, i.e. the pair force
   ``2 f (r / a_core) (1 - r^2/a_core^2)^3`` along ``e_ij`` for ``r < a_core``.

The pair force on ``i`` is ``-m_i m (p_i/rho_i^2 + p_j/rho_j^2 + S_ij) psi'(r) e_ij``, symmetric in
(i, j) up to the sign of ``e_ij``: antisymmetric, so momentum is conserved to round-off.

Boundaries
----------
Wall particles (two fixed rows per wall) take part in the density sum of the fluid, in the
pressure term and in the viscous term.  Their own values are set by ``wall_pressure``:

``"extrapolate"`` (default)
    ``p_b = sum_f p_f psi_bf / sum_f psi_bf`` (Adami, Hu & Adams 2012, without the
    body-force term, which vanishes on average for a force parallel to the wall) and
    ``rho_b`` from the inverse of the equation of state.  A fluid particle next to the
    wall then sees the same pressure on both sides: no spurious push into the wall and no
    density layer there, whatever the background pressure.
``"rho0"``
    ``rho_b = rho_0``, ``p_b = 0``.  With the background pressure of the equilibration
    (0.01 K) this pushes the first fluid rows into the wall.
``"summed"``
    the wall gets the summed density too (fluid neighbours plus the fixed wall-wall sum);
    the outer wall row has about half a kernel of neighbours, hence a large negative
    pressure that sucks fluid through the wall (measured: the run diverges).

and their velocity in the viscous term by ``wall_velocity``:

``"mirror"`` (default)
    ``v_b = 2 v_b,own - sum_f v_f psi_bf / sum_f psi_bf`` (Adami et al. 2012; ``v_own = 0``
    for a wall): the fluid velocity reflected through the wall, so the no-slip plane is the
    wall surface half a spacing outside the last fluid row, i.e. ``y = 0`` and ``y = w``.
``"zero"``
    the boundary particle's own velocity (zero for a wall); the no-slip plane then sits
    about 0.56 a0 further out, near the first wall row.

Proppant members (``members``)
------------------------------
``"boundary"`` (default of the method)
    members are moving boundary particles exactly like the walls: density partners,
    extrapolated pressure, mirrored velocity about their rigid-body velocity; the SPH pair
    forces on them go to their disk through (15).  No-slip and the fluid pressure act on the
    disk surface.
``"density"``
    members count in the density sum of their fluid neighbours (with the fluid mass ``m``:
    their two rings have the lattice spacing, like the walls) but feel no SPH force; disk and
    fluid interact by the spline force (14) only, as the paper states.
``"none"``
    members are invisible to SPH (the fluid next to a disk then has half a kernel of
    neighbours and a large tension).

The spline force (14) between members and fluid or walls is a separate
:class:`refsim.forces.SplineForce` assembled by the method.
"""
from __future__ import annotations

import numpy as np

from refsim import forces as _forces
from refsim.forces import PairSums, chunks, pair_sums
from refsim.interfaces import ForceModel
from refsim.pairs import as_slice, pairs_kdtree
from refsim.state import FLUID, PROPPANT, WALL

from .kernel import lucy, lucy_norm, lucy_with_gradient

WALL_PRESSURES = ("extrapolate", "rho0", "summed")
WALL_VELOCITIES = ("mirror", "zero")
MEMBERS = ("none", "density", "boundary")



class SPHForce(ForceModel):
    """SPH density, pressure, viscosity and core potential of eqs. (17)-(20) in one pass pair.

    Parameters
    ----------
    m : float
        Particle mass of fluid and wall particles (and the weight of a proppant member in the
        density sum).
    h : float
        Smoothing length = support of the Lucy kernel, ``a_cut`` (2.5 a in (32)).
    rho0 : float
        Equilibrium density of the equation of state (mutable: the equilibration changes it).
    B, gamma : float
        Equation of state (19), ``p = B ((rho/rho0)^gamma - 1)``.
    nu : float
        Kinematic viscosity, ``mu_i = nu rho_i``.
    eps_a2 : float
        ``eps a^2`` of (19).
    f_core, a_core : float
        Core potential (20); ``f_core = 0`` switches it off.
    wall_pressure, wall_velocity : str
        Boundary treatment, see the module docstring.
    members : {"none", "density", "boundary"}
        How proppant members take part in SPH, see the module docstring.
    shear_correction : bool
        Divide the viscous term by the local shear factor (:meth:`shear_factors`).
    rho_band : (float, float)
        :meth:`check` flags fluid densities outside ``rho_band * rho0``.
    """

    name = "sph"
    #: has a compiled twin of the pair loops of :meth:`add_forces` (:mod:`refsim_sph.compiled`),
    #: chosen by the instance attribute ``kernel`` (:mod:`refsim.kernels`); the choice is not run state
    compiled_kernel = True
    checkpoint_transient = ("kernel",)
    #: the force's parameters come from the scene: a checkpoint may not change them (refsim.checkpoint)
    checkpoint_derived = ("m", "h", "rho0", "B", "gamma", "nu", "eps_a2", "f_core", "a_core", "members",
                          "shear_correction", "rho_band", "cutoff", "kinds")

    def __init__(self, *, m: float, h: float, rho0: float, B: float, nu: float, gamma: float = 7.0,
                 eps_a2: float = 0.0, f_core: float = 0.0, a_core: float = 0.0,
                 wall_pressure: str = "extrapolate", wall_velocity: str = "mirror",
                 members: str = "density", shear_correction: bool = False, rho_band=(0.5, 1.5)):
        if not (m > 0 and h > 0 and rho0 > 0 and B > 0 and nu >= 0 and gamma > 0 and eps_a2 >= 0):
            raise ValueError(f"SPH force needs m, h, rho0, B, gamma > 0 and nu, eps_a2 >= 0; got "
                             f"m={m}, h={h}, rho0={rho0}, B={B}, gamma={gamma}, nu={nu}, eps_a2={eps_a2}")
        if f_core and not a_core > 0:
            raise ValueError(f"core potential needs a_core > 0, got {a_core}")
        if wall_pressure not in WALL_PRESSURES:
            raise ValueError(f"wall_pressure must be one of {WALL_PRESSURES}, got {wall_pressure!r}")
        if members not in MEMBERS:
            raise ValueError(f"members must be one of {MEMBERS}, got {members!r}")
        if wall_velocity not in WALL_VELOCITIES:
            raise ValueError(f"wall_velocity must be one of {WALL_VELOCITIES}, got {wall_velocity!r}")
        self.m, self.h, self.rho0, self.B, self.gamma, self.nu = map(float, (m, h, rho0, B, gamma, nu))
        self.eps_a2, self.f_core, self.a_core = float(eps_a2), float(f_core), float(a_core)
        self.wall_pressure, self.wall_velocity = wall_pressure, wall_velocity
        self.members = members
        self.shear_correction = bool(shear_correction)
        #: the rigid bodies whose members are boundary particles (for the rotation term of the
        #: mirrored velocities); set by the method
        self.bodies = None
        self.lam = None
        self.rho_band = tuple(map(float, rho_band))
        self.cutoff = self.h
        self.kinds = ((FLUID, FLUID), (FLUID, WALL)) + (((FLUID, PROPPANT),) if members != "none" else ())
        #: power-law carrier (8): ``{"n", "M", "gamma_0", "mu_max"}`` (see :meth:`local_viscosity`);
        #: None for the Newtonian ``nu``
        self.power_law = None
        self.mu = None        #: local dynamic viscosities of the last evaluation (power-law carrier)
        #: fixed wall-wall part of the wall density (``wall_pressure="summed"``), set by :meth:`prepare`
        self.wall_self_density = None
        self.rho = None       #: densities of the last evaluation (fluid and wall entries meaningful)
        self.p = None         #: pressures of the last evaluation

    @classmethod
    def example(cls):
        """A typical instance in units a0 = 1, m = 1 (rho0 = 1): h = 2.5, v_s ~ 2.45."""
        vs = np.sqrt(6.0)
        return cls(m=1.0, h=2.5, rho0=1.0, B=vs * vs / 7.0, nu=0.23 * 2.5 * vs, eps_a2=1e-3,
                   f_core=1.0, a_core=1.0, members="boundary")

    def __getstate__(self):
        d = self.__dict__.copy()
        d.update(rho=None, p=None, lam=None, mu=None)   # recomputed at the next evaluation
        return d

    # ------------------------------------------------------------------ helpers
    def pressure(self, rho):
        """Equation of state (19)."""
        return self.B * ((np.asarray(rho) / self.rho0) ** self.gamma - 1.0)

    def density_for_pressure(self, p):
        """Inverse of (19): ``rho0 (1 + p/B)^(1/gamma)`` (p clipped at -B)."""
        return self.rho0 * np.maximum(1.0 + np.asarray(p) / self.B, 1e-12) ** (1.0 / self.gamma)

    def bulk_modulus(self) -> float:
        """K = rho dp/drho at rho0 = gamma B."""
        return self.gamma * self.B

    def prepare(self, state, box) -> None:
        """Precompute the fixed wall-wall density sum (needed only for ``wall_pressure="summed"``)."""
        if self.wall_pressure != "summed":
            return
        wall = np.nonzero(state.kind == WALL)[0]
        rho = np.zeros(state.n)
        if len(wall):
            p = pairs_kdtree(state.x[wall], box, self.h)
            d = box.displacement(state.x[wall[p[:, 0]]] - state.x[wall[p[:, 1]]])
            wv = self.m * lucy(np.hypot(d[:, 0], d[:, 1]), self.h)
            rho[wall] = np.bincount(p[:, 0], wv, len(wall)) + np.bincount(p[:, 1], wv, len(wall))
        self.wall_self_density = rho

    def _pair_cache(self, state, pairs, sel):
        """Index sets within ``sel`` that stay valid until the neighbour list is rebuilt.

        Pairs come grouped by kind category (fluid-fluid, fluid-wall, fluid-proppant, ...,
        :data:`refsim.pairs.CATEGORY_ORDER`), so the force pairs are usually a prefix slice
        of ``sel`` and the fluid-fluid pairs a prefix of those: views, not gathers.

        "Solid" below means a boundary particle of the SPH sums: a wall particle, and a proppant
        member when ``members="boundary"``.  ``fsol`` are the fluid-solid pairs (positions in
        ``sel``), ``fsol_fluid`` / ``fsol_solid`` their fluid and solid ends, ``solid_all`` every
        solid particle and ``fsol_local`` the place of each pair's solid end in ``solid_all``.
        ``sums`` and ``force_sums`` are the incidence products (:class:`refsim.forces.PairSums`)
        of the density pairs and of the force pairs.
        """
        # kept on the pair list itself (like its incidence products, refsim.forces.pair_sums): when
        # the neighbour list drops its old Pairs before building the next, these go with it
        store = pairs.__dict__.setdefault("_caches", {})
        c = store.get(id(self))
        if c is not None and c["n"] == state.n:
            return c
        i, j = pairs.i[sel], pairs.j[sel]
        kind = state.kind
        ki, kj = kind.take(i), kind.take(j)        # take: several times faster than kind[i]
        solid_kind = np.zeros(256, bool)
        solid_kind[WALL] = True
        solid_kind[PROPPANT] = self.members == "boundary"
        si, sj = solid_kind.take(ki), solid_kind.take(kj)
        partner_i, partner_j = (ki == FLUID) | si, (kj == FLUID) | sj
        force_idx = np.nonzero(partner_i & partner_j)[0]
        force = as_slice(force_idx)
        fki, fkj = ki[force], kj[force]
        ff = as_slice(np.nonzero((fki == FLUID) & (fkj == FLUID))[0])
        fsol = np.nonzero(((ki == FLUID) & sj) | (si & (kj == FLUID)))[0]
        fsol_fluid = np.where(ki[fsol] == FLUID, i[fsol], j[fsol])
        fsol_solid = np.where(ki[fsol] == FLUID, j[fsol], i[fsol])
        fsf = np.nonzero(((fki == FLUID) & solid_kind.take(fkj)) | (solid_kind.take(fki) & (fkj == FLUID)))[0]
        solid = np.nonzero(solid_kind[kind])[0]
        local = np.full(state.n, -1, np.intp)
        local[solid] = np.arange(len(solid))
        fi, fj = i[force], j[force]
        c = dict(n=state.n, i=i, j=j, force=force, fi=fi, fj=fj, ff=ff,
                 fsol=as_slice(fsol), fsol_fluid=fsol_fluid, fsol_solid=fsol_solid,
                 fsol_local=local[fsol_solid],
                 fsol_sign=np.where(ki[fsol] == FLUID, 1.0, -1.0),
                 fsol_in_force=as_slice(fsf),
                 fsol_in_force_fluid=np.where(fki[fsf] == FLUID, fi[fsf], fj[fsf]),
                 fsol_in_force_solid=np.where(fki[fsf] == FLUID, fj[fsf], fi[fsf]),
                 solid_all=solid, walls_only=np.nonzero(kind == WALL)[0],
                 sums=pair_sums(pairs, sel, state.n))
        c["force_sums"] = c["sums"] if len(force_idx) == len(i) else PairSums(fi, fj, state.n)
        # partners of the shear factor of each force pair: (i, j), or (fluid, fluid) for a
        # fluid-solid pair (lambda_ij = lambda_f there)
        li, lj = fi.copy(), fj.copy()
        li[c["fsol_in_force"]] = c["fsol_in_force_fluid"]
        lj[c["fsol_in_force"]] = c["fsol_in_force_fluid"]
        c.update(li=li, lj=lj)
        store[id(self)] = c
        return c

    # ------------------------------------------------------------------ passes
    def densities(self, state, pairs, sel, w=None):
        """Density pass (17): ``rho_i = m psi(0) + sum_j m psi(r_ij)``; returns (rho, psi of the pairs)."""
        c = self._pair_cache(state, pairs, sel)
        if w is None:
            w = lucy(pairs.r[sel], self.h)
        rho = c["sums"].both(w)
        rho *= self.m
        rho += self.m * lucy_norm(self.h)
        return rho, w

    def wall_values(self, state, c, rho, p, w, dx=None, dy=None):
        """Set the solid particles' densities and pressures in place; return the velocities the viscous term uses.

        Solid particles are the walls and, with ``members="boundary"``, the proppant members.
        Mirror rule (``wall_velocity="mirror"``): ``v_b = 2 v_b,own - vbar_b + omega x (xbar_b - x_b)``
        with ``vbar_b``, ``xbar_b`` the kernel-weighted mean velocity and position of the fluid
        neighbours of b and ``omega`` the angular velocity of b's disk (0 for walls).  The last
        term makes a rigid motion of fluid and disk together stress free: without it (Adami et
        al.'s rule as such) a co-rotating fluid drives the disk's rotation (measured: disks
        spinning 1.3-1.5 times the fluid's half-vorticity in the channel at c = 0.15).
        """
        solid = c["solid_all"]
        v = state.v
        if not len(solid):
            return v
        nb = len(solid)
        fl_end, loc = c["fsol_fluid"], c["fsol_local"]
        wfs = w[c["fsol"]]

        def kernel_sum(weights):          # sum over each solid particle's fluid neighbours
            return np.bincount(loc, weights, nb)
        wsum = kernel_sum(wfs)
        has = wsum > 0
        inv = np.where(has, 1.0 / np.where(has, wsum, 1.0), 0.0)
        if self.wall_pressure == "summed":
            walls = c["walls_only"]
            if self.wall_self_density is None or len(self.wall_self_density) != state.n:
                raise RuntimeError("SPHForce.prepare(state, box) must be called for wall_pressure='summed'")
            rho_walls = rho[walls] + self.wall_self_density[walls]
        if self.wall_pressure == "rho0":
            rho[solid] = self.rho0
            p[solid] = 0.0
        else:
            p[solid] = kernel_sum(p[fl_end] * wfs) * inv
            rho[solid] = self.density_for_pressure(p[solid])
            if self.wall_pressure == "summed":
                rho[walls] = rho_walls
                p[walls] = self.pressure(rho_walls)
        if self.wall_velocity == "mirror":
            v = v.copy()
            for d in range(2):
                v[solid, d] = 2.0 * v[solid, d] - kernel_sum(v[fl_end, d] * wfs) * inv
            b = self.bodies
            if b is not None and self.members == "boundary" and b.n:
                # rigid-rotation term: omega x (xbar_b - x_b), xbar_b the kernel centroid of b's fluid
                om = np.zeros(state.n)
                om[b.members] = b.omega[b.owner]
                sgn = c["fsol_sign"] * wfs
                ox = kernel_sum(dx[c["fsol"]] * sgn) * inv
                oy = kernel_sum(dy[c["fsol"]] * sgn) * inv
                v[solid, 0] -= om[solid] * oy
                v[solid, 1] += om[solid] * ox
        return v

    def shear_factors(self, state, c, rho, dx, dy, G, gsum=None):
        """Local shear-viscosity factor of the viscous term, ``lambda_i`` (``shear_correction``).

        For a flow ``v_x(y)`` the viscous acceleration of (17), (19) at particle i is
        ``nu lambda_i v_x''`` with

        ``lambda_i = -(4 / rho_i) sum_j m x_ij^2 y_ij^2 psi'(r_ij) / (r_ij (r_ij^2 + eps a^2))``

        (all density partners j, members and walls included): 1 for an isotropic continuum,
        0.88-0.97 on a square lattice at h = 2.5 a0 depending on how its rows are registered
        (:func:`refsim_sph.kernel.lattice_shear_factor`).  Dividing ``S_ij`` by the pair mean
        ``(lambda_i + lambda_j) / 2`` (by ``lambda_f`` for a fluid-wall pair) makes the shear
        viscosity across the channel the prescribed ``nu`` whatever the particle arrangement;
        the pair term stays symmetric, so momentum is still conserved exactly.

        ``G`` is ``psi'(r) / (r (r^2 + eps a^2))`` of the pairs (shared with the force pass);
        ``gsum``, if given, is the sum ``sum_j x_ij^2 y_ij^2 G_ij`` at each particle already taken
        (:meth:`add_forces` takes it with the incidence product of the pairs).
        """
        if gsum is None:
            g = dx * dy
            g *= g
            g *= G
            gsum = c["sums"].both(g)
        lam = gsum * (-4.0 * self.m)
        lam /= rho
        np.maximum(lam, 0.25, out=lam)
        self.lam = lam
        return lam

    def local_viscosity(self, state, c, rho, v, dx, dy, dwr):
        """Dynamic viscosity of each fluid particle for the power-law carrier (8), ``mu = M gamma_dot^(n-1)``.

        The velocity gradient is the corrected SPH gradient
        ``grad v_i = -G_i B_i^-1``, ``G_i = sum_j V_j (v_j - v_i) (x) (psi'/r) r_ij``,
        ``B_i = sum_j V_j (psi'/r) r_ij (x) r_ij`` (``V_j = m / rho_j``; walls and members with the
        mirrored velocities of the viscous term), exact for a linear field on any arrangement;
        ``gamma_dot = sqrt(2 D:D)`` with ``D`` its symmetric part (``|dv_x/dy|`` for a shear flow
        ``v_x(y)``).  Regularised as ``M (gamma_dot^2 + gamma_0^2)^((n-1)/2)`` and capped at
        ``mu_max``, the value the time-step limit was set for (:func:`refsim_sph.params.power_law_parameters`).
        """
        pl = self.power_law
        n = state.n
        i, j = c["i"], c["j"]
        V = self.m / rho
        Vi, Vj = V[i], V[j]

        def acc(wt):
            return np.bincount(i, wt * Vj, n) + np.bincount(j, wt * Vi, n)
        ux = (v[j, 0] - v[i, 0]) * dwr
        uy = (v[j, 1] - v[i, 1]) * dwr
        gxx, gxy, gyx, gyy = acc(ux * dx), acc(ux * dy), acc(uy * dx), acc(uy * dy)
        t = dwr * dx
        bxx, bxy = acc(t * dx), acc(t * dy)
        byy = acc(dwr * dy * dy)
        det = bxx * byy - bxy * bxy
        fl = state.kind == FLUID
        det = np.where(fl & (det != 0), det, 1.0)
        ixx, ixy, iyy = byy / det, -bxy / det, bxx / det
        lxx = -(gxx * ixx + gxy * ixy)          # d v_x / d x
        lxy = -(gxx * ixy + gxy * iyy)          # d v_x / d y
        lyx = -(gyx * ixx + gyy * ixy)
        lyy = -(gyx * ixy + gyy * iyy)
        dxy = 0.5 * (lxy + lyx)
        gd2 = 2.0 * (lxx * lxx + lyy * lyy) + 4.0 * dxy * dxy
        mu = pl["M"] * (gd2 + pl["gamma_0"] ** 2) ** (0.5 * (pl["n"] - 1.0))
        np.minimum(mu, pl["mu_max"], out=mu)
        mu[~fl] = pl["mu_max"]                   # never used: boundary pairs take the fluid's
        self.shear_rate = np.where(fl, np.sqrt(gd2), 0.0)
        return mu

    def add_forces(self, state, pairs, sel) -> float:
        """Density pass, boundary values, then the force pass of (17)-(20) on the same pairs.

        One kernel evaluation serves both passes: ``psi`` for the density (17) and
        ``G = psi'(r) / (r (r^2 + eps a^2))``, which carries the whole geometry of the viscous
        term (19) and of the shear factors; the pressure part uses ``psi'(r) / r``.  The pair
        arithmetic runs in blocks of :data:`refsim.forces.CHUNK` pairs so that its temporaries stay
        in cache, and every sum over pairs (density, shear factors, ``F_x``, ``F_y``) is one
        product with the pair incidence matrix (:class:`refsim.forces.PairSums`), a single pass
        over the pairs where ``np.bincount`` needs one per end (:func:`sph_forces_plain` is the
        readable reference, tested equal).  Adds to ``state.f`` and returns the core-potential
        energy (20) (the SPH internal energy of the equation of state is not tracked).
        """
        c = self._pair_cache(state, pairs, sel)
        if getattr(self, "kernel", None) == "compiled" and self._compiled_applies(c):
            return self._add_forces_compiled(state, pairs, sel, c)
        h = self.h
        r2 = pairs.r2[sel]
        dx_all, dy_all = pairs.dx[sel], pairs.dy[sel]
        m_pairs = len(r2)
        shear = self.shear_correction
        # pass 1: kernel values psi, psi'/r and G of every density pair, and the summands
        # x^2 y^2 G of the shear factors
        w, dwr, G = np.empty(m_pairs), np.empty(m_pairs), np.empty(m_pairs)
        g_shear = np.empty(m_pairs) if shear else None
        for s in chunks(m_pairs):
            r = np.sqrt(r2[s])
            lucy_with_gradient(r, h, out=(w[s], dwr[s]))
            g = np.add(r2[s], self.eps_a2, out=G[s])
            np.divide(dwr[s], g, out=g)
            if shear:
                t = np.multiply(dx_all[s], dy_all[s], out=r)
                t *= t
                np.multiply(t, g, out=g_shear[s])
        c["kernel"] = (m_pairs, w, dwr, G)      # for local_rates at these positions (goes with the list)
        rho = c["sums"].both(w)
        rho *= self.m
        rho += self.m * lucy_norm(self.h)
        p = self.pressure(rho)
        v = self.wall_values(state, c, rho, p, w, dx_all, dy_all)
        self.rho, self.p = rho, p
        lam = self.shear_factors(state, c, rho, dx_all, dy_all, G, gsum=c["sums"].both(g_shear)) if shear else None
        q = None
        if self.power_law is not None:
            self.mu = self.local_viscosity(state, c, rho, v, dx_all, dy_all, dwr)
            q = 1.0 / self.mu
        # pass 2: force on the fluid-fluid and fluid-solid pairs (a prefix of the density pairs)
        fs = c["force"]
        i, j = c["fi"], c["fj"]
        dx, dy, Gf, dwf, r2f = dx_all[fs], dy_all[fs], G[fs], dwr[fs], r2[fs]
        vx, vy = np.ascontiguousarray(v[:, 0]), np.ascontiguousarray(v[:, 1])
        pr = p / (rho * rho)
        ff = c["ff"]
        core_in_loop = bool(self.f_core) and isinstance(ff, slice) and ff.start == 0
        n_core = ff.stop if core_in_loop else 0
        core_r2 = self.a_core * self.a_core
        # shear-factor partners: (i, j) itself on the fluid-fluid prefix, c["li"], c["lj"] beyond
        n_ff = ff.stop if isinstance(ff, slice) and ff.start == 0 else 0
        pe = 0.0
        fx, fy = np.empty(len(i)), np.empty(len(i))
        nb = min(len(i), _forces.CHUNK)   # block buffers for the gathers
        b1, b2 = np.empty(nb), np.empty(nb)

        def pair_sum(a, ii, jj, out):
            """``a[i] + a[j]`` of a block into ``out`` (``take`` with mode="clip" writes ``out``
            unbuffered; the indices are valid by construction)."""
            a.take(ii, out=out, mode="clip")
            out += a.take(jj, out=b2[: len(ii)], mode="clip")
            return out

        def pair_diff(a, ii, jj, out):
            """``a[i] - a[j]`` of a block into ``out``."""
            a.take(ii, out=out, mode="clip")
            out -= a.take(jj, out=b2[: len(ii)], mode="clip")
            return out
        for s in chunks(len(i)):
            ii, jj = i[s], j[s]
            k = len(ii)
            # viscous part: -16 nu (v_ij . r_ij) G / (rho_i + rho_j) [/ lambda_ij]
            vr = pair_diff(vx, ii, jj, fx[s])
            vr *= dx[s]
            t = pair_diff(vy, ii, jj, fy[s])
            t *= dy[s]
            vr += t
            if q is None:
                den = pair_sum(rho, ii, jj, b1[:k])
            else:
                # (19) with local viscosities: 16 mu_i mu_j / (rho_i rho_j (mu_i + mu_j)); a solid
                # partner takes the fluid particle's mu (li = lj = the fluid end)
                den = rho[ii] * rho[jj]
                den *= q[c["li"][s]] + q[c["lj"][s]]
            if lam is not None:
                lp = pair_sum(lam, *((ii, jj) if s.stop <= n_ff else (c["li"][s], c["lj"][s])), t)
                lp *= 0.5
                den *= lp
            vr *= Gf[s]
            vr /= den
            vr *= -16.0 if q is not None else -16.0 * self.nu
            # pressure part (p_i / rho_i^2 + p_j / rho_j^2) psi'/r
            coef = pair_sum(pr, ii, jj, b1[:k])
            coef *= dwf[s]
            coef += vr
            coef *= -self.m * self.m
            if s.start < n_core:
                # core (20): only the pairs closer than a_core (a few per cent) have a nonzero term
                r2k = r2f[s][: min(s.stop, n_core) - s.start]
                near = np.flatnonzero(r2k < core_r2)
                q3, e = self._core(r2k.take(near))
                pe += e
                coef[near] += q3
            np.multiply(dx[s], coef, out=fx[s])
            np.multiply(dy[s], coef, out=fy[s])
        if self.f_core and not core_in_loop:
            # the fluid-fluid pairs are not a prefix of the force pairs (pairs not grouped by
            # kind, e.g. a Pairs built by hand): the core term on its own
            q3, pe = self._core(r2f[ff])
            fx[ff] += dx[ff] * q3
            fy[ff] += dy[ff] * q3
        fsum = c["force_sums"]
        state.f[:, 0] += fsum.antisym(fx)
        state.f[:, 1] += fsum.antisym(fy)
        return pe

    @staticmethod
    def _compiled_applies(c) -> bool:
        """The compiled twin takes the core term (20) on a prefix of the force pairs, as the NumPy
        path does for pairs grouped by kind (a list built by hand, in another order, stays NumPy)."""
        ff = c["ff"]
        return isinstance(ff, slice) and (ff.start == 0 or ff.start == ff.stop)

    def _add_forces_compiled(self, state, pairs, sel, c) -> float:
        """:meth:`add_forces` with its two pair loops compiled (:func:`refsim_sph.compiled.density_pass`,
        :func:`refsim_sph.compiled.force_pass`): the same operations per pair and the same summation
        order, hence the same bits; the per-particle steps between them are the NumPy ones."""
        from .compiled import density_pass, force_pass
        cont = np.ascontiguousarray
        h = self.h
        r2 = cont(pairs.r2[sel])
        dx_all, dy_all = cont(pairs.dx[sel]), cont(pairs.dy[sel])
        m_pairs, n = len(r2), state.n
        shear = self.shear_correction
        w, dwr, G = np.empty(m_pairs), np.empty(m_pairs), np.empty(m_pairs)
        rho, gsum = np.zeros(n), np.zeros(n if shear else 1)
        norm = lucy_norm(h)
        density_pass(cont(c["i"]), cont(c["j"]), r2, dx_all, dy_all, w, dwr, G, rho, gsum, 1.0 / h, norm,
                     -12.0 * norm / (h * h), self.eps_a2, shear)
        c["kernel"] = (m_pairs, w, dwr, G)      # for local_rates at these positions (goes with the list)
        rho *= self.m
        rho += self.m * lucy_norm(self.h)
        p = self.pressure(rho)
        v = self.wall_values(state, c, rho, p, w, dx_all, dy_all)
        self.rho, self.p = rho, p
        lam = self.shear_factors(state, c, rho, dx_all, dy_all, G, gsum=gsum) if shear else None
        q = None
        if self.power_law is not None:
            self.mu = self.local_viscosity(state, c, rho, v, dx_all, dy_all, dwr)
            q = 1.0 / self.mu
        fs, ff = c["force"], c["ff"]
        n_core = ff.stop if self.f_core and ff.start == 0 else 0
        ac = self.a_core if self.f_core else 1.0
        fsum = np.zeros((n, 2))
        dummy = np.zeros(1)
        e = force_pass(cont(c["fi"]), cont(c["fj"]), cont(c["li"]), cont(c["lj"]), cont(dx_all[fs]),
                       cont(dy_all[fs]), cont(G[fs]), cont(dwr[fs]), cont(r2[fs]),
                       np.column_stack([v[:, 0], v[:, 1], rho, p / (rho * rho)]),
                       dummy if lam is None else lam, dummy if q is None else q, lam is not None, q is not None,
                       -16.0 if q is not None else -16.0 * self.nu, -self.m * self.m,
                       n_core, -1.0 / (ac * ac), 2.0 * self.f_core / ac, fsum)
        state.f += fsum
        return self.f_core * ac / 4.0 * float(e) if self.f_core else 0.0

    def local_rates(self, state, pairs, sel):
        """Viscous damping rate of each fluid particle along x and y (:meth:`ForceModel.local_rates`).

        Linearising the viscous part of (19) in ``v_i`` (partners fixed):
        ``gamma_i,d = sum_j 16 nu m G_ij x_ij,d^2 / ((rho_i + rho_j) lambda_ij) (1 + w_ij / W_j)``
        with ``G = -psi'(r) / (r (r^2 + eps a^2))`` and, for a solid partner j with
        mirrored velocity, ``w_ij / W_j`` the weight of i among j's fluid neighbours: a member
        that sees only i mirrors i's own velocity, which doubles the pair's damping.  In the
        bulk at the viscous limit ``gamma dt ~ 1.1``; a fluid particle in a gap between two
        disks reaches 1.7-1.8 (measured at N = 4e4, c = 0.3) and, with the contact stiffness of
        (14) beside it, crosses the leap-frog bound ``2 gamma dt + omega^2 dt^2 = 4``.  The
        pressure and core (20) stiffnesses are left out: ``omega^2 dt^2`` of either is below 0.2
        at the sound limit.  Uses the densities, shear factors and kernel values of the last
        evaluation: evaluate the forces at the current positions first (as ``Simulation.stability`` does).

        The sum over partners is the symmetric incidence product of the pair terms (both ends
        take ``g_ij``); the mirror share ``w_ij / W_j`` is added on the fluid-solid pairs alone.
        Only fluid particles' entries are kept (a solid particle's rate is not used)."""
        if self.rho is None or len(self.rho) != state.n:
            return None, None
        c = self._pair_cache(state, pairs, sel)
        n = state.n
        r2 = pairs.r2[sel]
        k = c.get("kernel")
        if k is not None and k[0] == len(r2):
            w, Gn = k[1], k[3]                  # the kernel of the last evaluation (same positions)
        else:
            w, dwr = lucy_with_gradient(np.sqrt(r2), self.h)
            Gn = dwr / (r2 + self.eps_a2)
        # Gn = psi'/(r (r^2 + eps a^2)) = -G (<= 0): the constants below carry the sign
        fs = c["force"]
        fi, fj, li, lj = c["fi"], c["fj"], c["li"], c["lj"]
        Gf = Gn[fs]
        dx, dy = pairs.dx[sel][fs], pairs.dy[sel][fs]
        power_law = self.power_law is not None and self.mu is not None and len(self.mu) == n
        q = 1.0 / self.mu if power_law else None
        lam = self.lam if self.lam is not None and self.shear_correction else None
        rho = self.rho
        gx, gy = np.empty(len(fi)), np.empty(len(fi))
        for s in chunks(len(fi)):         # blocks: the temporaries stay in cache (see CHUNK)
            a, b = fi[s], fj[s]
            if power_law:
                coef = (-16.0 * self.m) * Gf[s] / (rho.take(a) * rho.take(b) * (q.take(li[s]) + q.take(lj[s])))
            else:
                coef = (-16.0 * self.nu * self.m) * Gf[s] / (rho.take(a) + rho.take(b))
            if lam is not None:
                coef /= 0.5 * (lam.take(li[s]) + lam.take(lj[s]))
            np.multiply(coef * dx[s], dx[s], out=gx[s])
            np.multiply(coef * dy[s], dy[s], out=gy[s])
        gamma = np.column_stack([c["force_sums"].both(gx), c["force_sums"].both(gy)])
        g = (gx, gy)
        if self.wall_velocity == "mirror" and len(c["solid_all"]):
            # the mirror share of the fluid end of each fluid-solid pair: g_ij w_ij / W_j
            W = np.zeros(n)
            W[c["solid_all"]] = np.bincount(c["fsol_local"], w[c["fsol"]], len(c["solid_all"]))
            sf = c["fsol_in_force"]
            solid_end = c["fsol_in_force_solid"]
            share = w[fs][sf] / np.maximum(W[solid_end], 1e-300)
            fl_end = c["fsol_in_force_fluid"]
            for d in range(2):
                gamma[:, d] += np.bincount(fl_end, g[d][sf] * share, n)
        gamma *= (state.kind == FLUID)[:, None]
        return gamma, None

    def _core(self, r2):
        """Core potential (20) of fluid pairs at squared distances ``r2``: the pair-force
        coefficient along ``r_ij``, ``(2 f / a_core) (1 - r^2/a_core^2)^3`` (force ``coef r_ij``),
        and the energy ``f a_core / 4 sum (1 - r^2/a_core^2)^4``."""
        ac = self.a_core
        q = np.multiply(r2, -1.0 / (ac * ac))
        q += 1.0
        np.maximum(q, 0.0, out=q)
        q3 = q * q
        q3 *= q
        energy = self.f_core * ac / 4.0 * float(np.multiply(q3, q).sum())   # not np.dot: BLAS threads
        q3 *= 2.0 * self.f_core / ac
        return q3, energy

    # ------------------------------------------------------------------ diagnostics
    def fluid_pressure(self, state) -> float:
        """Mean pressure of the fluid particles at the last evaluation."""
        fl = state.kind == FLUID
        return float(np.mean(self.p[fl])) if self.p is not None and fl.any() else float("nan")

    def check(self, state) -> str | None:
        """Flag fluid densities outside ``rho_band * rho0`` (e.g. a void or a collapse)."""
        if self.rho is None or len(self.rho) != state.n:
            return None
        fl = state.kind == FLUID
        if not fl.any():
            return None
        x = self.rho[fl] / self.rho0
        lo, hi = self.rho_band
        bad = (x < lo) | (x > hi) | ~np.isfinite(x)
        if bad.any():
            k = int(np.argmax(np.abs(np.nan_to_num(x - 1.0, nan=np.inf))))
            return (f"SPH density rho/rho0 = {x[k]:.3g} outside [{lo}, {hi}] for {int(bad.sum())} "
                    f"fluid particles")
        return None


def sph_forces_plain(x, v, kind, box, *, m, h, rho0, B, nu, gamma=7.0, eps_a2=0.0, f_core=0.0, a_core=0.0,
                     wall_pressure="extrapolate", wall_velocity="mirror", members="density",
                     shear_correction=False, wall_self_density=None, fixed=None, body=None, omega=None):
    """Readable O(N^2) loops computing what :class:`SPHForce` computes (teaching reference).

    Returns ``(F, rho, p)``: forces on every particle, densities and pressures (fluid and
    boundary entries meaningful).  Pairs the neighbour list leaves out (two fixed particles,
    two members of one body) are skipped.  ``omega`` is the angular velocity of each particle's
    disk (members) for the rotation term of the mirrored velocities.
    """
    n = len(x)
    omega = np.zeros(n) if omega is None else np.asarray(omega, float)
    fixed = (np.asarray(kind) == WALL) if fixed is None else np.asarray(fixed)
    body = np.full(n, -1) if body is None else np.asarray(body)

    def sep(a, b):
        d = box.displacement(np.array(x[a] - x[b], dtype=float))
        return d, float(np.hypot(d[0], d[1]))

    def psi(r):
        return 5.0 / (np.pi * h * h) * (1 + 3 * r / h) * (1 - r / h) ** 3 if r < h else 0.0

    def dpsi(r):
        return -12.0 * 5.0 / (np.pi * h * h) * (r / h) / h * (1 - r / h) ** 2 if r < h else 0.0

    def listed(a, b):   # what the neighbour list keeps
        return not (fixed[a] and fixed[b]) and not (body[a] >= 0 and body[a] == body[b])

    def density_pair(a, b):   # the kinds SPHForce declares
        ka, kb = kind[a], kind[b]
        if (ka, kb) in ((FLUID, FLUID), (FLUID, WALL), (WALL, FLUID)):
            return True
        return members != "none" and {ka, kb} == {FLUID, PROPPANT}

    def is_boundary(a):
        return kind[a] == WALL or (kind[a] == PROPPANT and members == "boundary")

    def sph_partner(a):
        return kind[a] == FLUID or is_boundary(a)

    # 1. density by summation (17), self term included
    rho = np.full(n, m * 5.0 / (np.pi * h * h))
    for a in range(n):
        for b in range(a + 1, n):
            if listed(a, b) and density_pair(a, b):
                _, r = sep(a, b)
                rho[a] += m * psi(r)
                rho[b] += m * psi(r)
    p = np.array([B * ((rho[a] / rho0) ** gamma - 1.0) for a in range(n)])
    # 2. boundary values from the fluid neighbours
    vel = np.array(v, dtype=float).copy()
    p_fluid = p.copy()
    for b in range(n):
        if not is_boundary(b):
            continue
        wsum, psum, vsum, xsum = 0.0, 0.0, np.zeros(2), np.zeros(2)
        for f in range(n):
            if kind[f] == FLUID and listed(b, f):
                d, r = sep(f, b)                  # x_f - x_b
                wsum += psi(r)
                psum += p_fluid[f] * psi(r)
                vsum += np.asarray(v[f]) * psi(r)
                xsum += d * psi(r)
        if wall_pressure == "rho0":
            rho[b], p[b] = rho0, 0.0
        elif wall_pressure == "summed" and kind[b] == WALL:
            rho[b] += wall_self_density[b]
            p[b] = B * ((rho[b] / rho0) ** gamma - 1.0)
        else:
            p[b] = psum / wsum if wsum > 0 else 0.0
            rho[b] = rho0 * max(1.0 + p[b] / B, 1e-12) ** (1.0 / gamma)
        if wall_velocity == "mirror":
            vel[b] = 2.0 * np.asarray(v[b]) - (vsum / wsum if wsum > 0 else 0.0)
            if kind[b] == PROPPANT and wsum > 0:
                off = xsum / wsum                 # kernel centroid of the fluid, relative to b
                vel[b] += omega[b] * np.array([-off[1], off[0]])
    # 3. local shear factors lambda_i (optional)
    lam = np.ones(n)
    if shear_correction:
        lam = np.zeros(n)
        for a in range(n):
            for b in range(a + 1, n):
                if listed(a, b) and density_pair(a, b):
                    d, r = sep(a, b)
                    g = d[0] ** 2 * d[1] ** 2 * dpsi(r) / r / (r * r + eps_a2)
                    lam[a] += g
                    lam[b] += g
        lam = np.maximum(-4.0 * m * lam / rho, 0.25)
    # 4. forces (17), (19), (20)
    F = np.zeros((n, 2))
    for a in range(n):
        for b in range(a + 1, n):
            if not (listed(a, b) and density_pair(a, b) and sph_partner(a) and sph_partner(b)):
                continue
            d, r = sep(a, b)
            if r >= h:
                continue
            S = -16.0 * nu / (rho[a] + rho[b]) * np.dot(vel[a] - vel[b], d) / (r * r + eps_a2)
            if shear_correction:
                if is_boundary(a) or is_boundary(b):
                    S /= lam[a] if kind[a] == FLUID else lam[b]
                else:
                    S /= 0.5 * (lam[a] + lam[b])
            fmag = -m * m * (p[a] / rho[a] ** 2 + p[b] / rho[b] ** 2 + S) * dpsi(r)  # along e_ab
            if f_core and kind[a] == FLUID and kind[b] == FLUID and r < a_core:
                fmag += 2.0 * f_core * (r / a_core) * (1 - r * r / a_core ** 2) ** 3
            F[a] += fmag * d / r
            F[b] -= fmag * d / r
    return F, rho, p
