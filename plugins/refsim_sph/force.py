"""The SPH force model of section 3.2: density (17), pressure and viscous term (19), core (20).

One :class:`SPHForce` evaluates, on one set of pair arrays per step,

1. the density by summation (17), ``rho_i = sum_j m psi(r_ij)`` (self term included),
   with the Lucy kernel (18);
2. the wall values (see *Walls* below);
3. the acceleration (17) with the Tait/Monaghan pressure and viscous term (19)::

       dv_i/dt = - sum_j m (p_i/rho_i^2 + p_j/rho_j^2 + S_ij) psi'(r_ij) e_ij
       p_i  = B ((rho_i / rho_0)^gamma - 1)
       S_ij = - 16 mu_i mu_j / (rho_i rho_j (mu_i + mu_j)) (v_ij . r_ij) / (r_ij^2 + eps a^2)

   with ``mu_i = nu rho_i``, so ``S_ij = -16 nu / (rho_i + rho_j) (v_ij . r_ij)/(r^2 + eps a^2)``.
   **Reading of the paper:** (19) writes ``mu_i = alpha a_cut v_s rho_i / 8`` and (32) gives
   ``beta / (a_cut v_s) = 0.23`` for a ``beta`` that appears nowhere else.  We read beta as the
   kinematic viscosity ``nu = mu_i / rho_i = 0.23 a_cut v_s`` (= 0.4225 at N = 4e4; i.e.
   ``alpha = 8 * 0.23``), which is what gives the paper's Re ~ 30 with its body force
   ``m g / f = 6e-5`` (DESIGN.md).  The factor 16 makes the continuum limit of the viscous
   term exactly ``nu laplacian(v)`` in 2D (plus a bulk part ``2 nu grad div v``);
4. the purely repulsive core potential (20) between fluid particles,
   ``Phi(r) = f a_core / 4 (1 - r^2/a_core^2)^4``, i.e. the pair force
   ``2 f (r / a_core) (1 - r^2/a_core^2)^3`` along ``e_ij`` for ``r < a_core``.

The pair force on ``i`` is ``-m_i m (p_i/rho_i^2 + p_j/rho_j^2 + S_ij) psi'(r) e_ij``, symmetric in
(i, j) up to the sign of ``e_ij``: antisymmetric, so momentum is conserved to round-off.

Walls
-----
Wall particles (two fixed rows per wall) take part in the density sum of the fluid, in the
pressure term and in the viscous term.  Their own values are set by ``wall_pressure``:

``"extrapolate"`` (default)
    ``p_w = sum_f p_f psi_wf / sum_f psi_wf`` (Adami, Hu & Adams 2012, without the
    body-force term, which vanishes on average for a force parallel to the wall) and
    ``rho_w`` from the inverse of the equation of state.  A fluid particle next to the
    wall then sees the same pressure on both sides: no spurious push into the wall and no
    density layer there, whatever the background pressure.
``"rho0"``
    ``rho_w = rho_0``, ``p_w = 0``.  With the background pressure of the equilibration
    (0.01 K) this pushes the first fluid rows into the wall.
``"summed"``
    the wall gets the summed density too (fluid neighbours plus the fixed wall-wall sum);
    the outer wall row has half a kernel of neighbours, hence a large negative pressure.

and their velocity in the viscous term by ``wall_velocity``:

``"mirror"`` (default)
    ``v_w = 2 v_wall - sum_f v_f psi_wf / sum_f psi_wf`` with ``v_wall = 0`` (Adami et al.
    2012): the fluid velocity reflected through the wall, so the no-slip plane is the wall
    surface, half a spacing outside the last fluid row, i.e. ``y = 0`` and ``y = w``.
``"zero"``
    the wall particles' own (zero) velocity; the no-slip plane then sits near the first
    wall row, so the profile is fast by about ``3 a0 / w`` relative to ``w = n a0``.

Proppant members
----------------
With ``members_in_density`` (default) proppant members count in the density sum of their
fluid neighbours with the fluid mass ``m`` (their two rings have the lattice spacing, like
the walls), so the fluid next to a disk has a complete kernel and no artificial tension.
They feel no SPH pressure or viscous force: as the paper says, proppant and fluid interact
by the spline force (14) only (a separate :class:`refsim.forces.SplineForce`).
"""
from __future__ import annotations

import numpy as np

from refsim.forces import accumulate
from refsim.interfaces import ForceModel
from refsim.state import FLUID, PROPPANT, WALL

from .kernel import lucy, lucy_dpsi_over_r, lucy_norm

WALL_PRESSURES = ("extrapolate", "rho0", "summed")
WALL_VELOCITIES = ("mirror", "zero")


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
        Wall treatment, see the module docstring.
    members_in_density : bool
        Proppant members count in the fluid density sum.
    rho_band : (float, float)
        :meth:`check` flags fluid densities outside ``rho_band * rho0``.
    """

    name = "sph"

    def __init__(self, *, m: float, h: float, rho0: float, B: float, nu: float, gamma: float = 7.0,
                 eps_a2: float = 0.0, f_core: float = 0.0, a_core: float = 0.0,
                 wall_pressure: str = "extrapolate", wall_velocity: str = "mirror",
                 members_in_density: bool = True, rho_band=(0.5, 1.5)):
        if not (m > 0 and h > 0 and rho0 > 0 and B > 0 and nu >= 0 and gamma > 0 and eps_a2 >= 0):
            raise ValueError(f"SPH force needs m, h, rho0, B, gamma > 0 and nu, eps_a2 >= 0; got "
                             f"m={m}, h={h}, rho0={rho0}, B={B}, gamma={gamma}, nu={nu}, eps_a2={eps_a2}")
        if f_core and not a_core > 0:
            raise ValueError(f"core potential needs a_core > 0, got {a_core}")
        if wall_pressure not in WALL_PRESSURES:
            raise ValueError(f"wall_pressure must be one of {WALL_PRESSURES}, got {wall_pressure!r}")
        if wall_velocity not in WALL_VELOCITIES:
            raise ValueError(f"wall_velocity must be one of {WALL_VELOCITIES}, got {wall_velocity!r}")
        self.m, self.h, self.rho0, self.B, self.gamma, self.nu = map(float, (m, h, rho0, B, gamma, nu))
        self.eps_a2, self.f_core, self.a_core = float(eps_a2), float(f_core), float(a_core)
        self.wall_pressure, self.wall_velocity = wall_pressure, wall_velocity
        self.members_in_density = bool(members_in_density)
        self.rho_band = tuple(map(float, rho_band))
        self.cutoff = self.h
        self.kinds = ((FLUID, FLUID), (FLUID, WALL)) + (((FLUID, PROPPANT),) if members_in_density else ())
        #: fixed wall-wall part of the wall density (``wall_pressure="summed"``), set by :meth:`prepare`
        self.wall_self_density = None
        self.rho = None       #: densities of the last evaluation (fluid and wall entries meaningful)
        self.p = None         #: pressures of the last evaluation
        self._cache = None

    @classmethod
    def example(cls):
        """A typical instance in units a0 = 1, m = 1 (rho0 = 1): h = 2.5, v_s ~ 2.45."""
        vs = np.sqrt(6.0)
        return cls(m=1.0, h=2.5, rho0=1.0, B=vs * vs / 7.0, nu=0.23 * 2.5 * vs, eps_a2=1e-3,
                   f_core=1.0, a_core=1.0)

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
        from refsim.pairs import pairs_kdtree
        wall = np.nonzero(state.kind == WALL)[0]
        rho = np.zeros(state.n)
        if len(wall):
            p = pairs_kdtree(state.x[wall], box, self.h)
            d = box.displacement(state.x[wall[p[:, 0]]] - state.x[wall[p[:, 1]]])
            wv = self.m * lucy(np.hypot(d[:, 0], d[:, 1]), self.h)
            rho[wall] = np.bincount(p[:, 0], wv, len(wall)) + np.bincount(p[:, 1], wv, len(wall))
        self.wall_self_density = rho

    def _pair_cache(self, state, pairs, sel):
        """Index sets within ``sel`` that stay valid until the neighbour list is rebuilt."""
        c = self._cache
        if c is not None and c["pairs"] is pairs and c["n"] == state.n:
            return c
        i, j = pairs.i[sel], pairs.j[sel]
        ki, kj = state.kind[i], state.kind[j]
        sph_i = (ki == FLUID) | (ki == WALL)
        sph_j = (kj == FLUID) | (kj == WALL)
        force = np.nonzero(sph_i & sph_j)[0]
        ff = (ki[force] == FLUID) & (kj[force] == FLUID)
        fw = np.nonzero(((ki == FLUID) & (kj == WALL)) | ((ki == WALL) & (kj == FLUID)))[0]
        fw_fluid = np.where(ki[fw] == FLUID, i[fw], j[fw])
        fw_wall = np.where(ki[fw] == FLUID, j[fw], i[fw])
        all_force = len(force) == len(i)
        c = dict(pairs=pairs, n=state.n, i=i, j=j, force=slice(None) if all_force else force,
                 fi=i if all_force else i[force], fj=j if all_force else j[force],
                 ff=np.nonzero(ff)[0], all_ff=bool(ff.all()), fw=fw, fw_fluid=fw_fluid, fw_wall=fw_wall,
                 walls=np.unique(fw_wall), fluid=np.nonzero(state.kind == FLUID)[0],
                 wall_all=np.nonzero(state.kind == WALL)[0])
        self._cache = c
        return c

    # ------------------------------------------------------------------ passes
    def densities(self, state, pairs, sel, w=None):
        """Density pass (17): fluid densities by summation; returns (rho, psi of the pairs)."""
        c = self._pair_cache(state, pairs, sel)
        n = state.n
        r = pairs.r[sel]
        if w is None:
            w = lucy(r, self.h)
        mw = self.m * w
        rho = np.bincount(c["i"], mw, n) + np.bincount(c["j"], mw, n)
        rho += self.m * lucy_norm(self.h)
        return rho, w

    def wall_values(self, state, c, rho, p, w):
        """Set wall densities, pressures and effective velocities in place; returns v_eff."""
        walls = c["wall_all"]
        v = state.v
        if not len(walls):
            return v
        n = state.n
        if self.wall_pressure == "rho0":
            rho[walls] = self.rho0
            p[walls] = 0.0
        elif self.wall_pressure == "summed":
            if self.wall_self_density is None or len(self.wall_self_density) != n:
                raise RuntimeError("SPHForce.prepare(state, box) must be called for wall_pressure='summed'")
            rho[walls] += self.wall_self_density[walls]
            p[walls] = self.pressure(rho[walls])
        fw, ff_, ww = c["fw"], c["fw_fluid"], c["fw_wall"]
        need_sums = self.wall_pressure == "extrapolate" or self.wall_velocity == "mirror"
        if need_sums:
            wfw = w[fw]
            wsum = np.bincount(ww, wfw, n)[walls]
            has = wsum > 0
            inv = np.where(has, 1.0 / np.where(has, wsum, 1.0), 0.0)
        if self.wall_pressure == "extrapolate":
            p[walls] = np.bincount(ww, p[ff_] * wfw, n)[walls] * inv
            rho[walls] = self.density_for_pressure(p[walls])
        if self.wall_velocity == "mirror":
            v = v.copy()
            v[walls, 0] = -np.bincount(ww, v[ff_, 0] * wfw, n)[walls] * inv
            v[walls, 1] = -np.bincount(ww, v[ff_, 1] * wfw, n)[walls] * inv
        else:
            v = v.copy()
            v[walls] = 0.0
        return v

    def add_forces(self, state, pairs, sel) -> float:
        c = self._pair_cache(state, pairs, sel)
        r = pairs.r[sel]
        h = self.h
        w = lucy(r, h)
        rho, _ = self.densities(state, pairs, sel, w)
        p = self.pressure(rho)
        v = self.wall_values(state, c, rho, p, w)
        self.rho, self.p = rho, p
        # force pass on fluid-fluid and fluid-wall pairs
        fsel = c["force"]
        i, j = c["fi"], c["fj"]
        rf = r if isinstance(fsel, slice) else r[fsel]
        dr = pairs.dr[sel]
        if not isinstance(fsel, slice):
            dr = dr[fsel]
        ri, rj = rho[i], rho[j]
        P = p[i] / (ri * ri) + p[j] / (rj * rj)
        dv = v[i] - v[j]
        vr = dv[:, 0] * dr[:, 0] + dv[:, 1] * dr[:, 1]
        S = (-16.0 * self.nu) * vr / ((ri + rj) * (rf * rf + self.eps_a2))
        coef = (-self.m * self.m) * (P + S) * lucy_dpsi_over_r(rf, h)
        pe = 0.0
        if self.f_core:
            ac = self.a_core
            if c["all_ff"]:
                rr = rf
                s = np.maximum(1.0 - rr * rr / (ac * ac), 0.0)
                coef += (2.0 * self.f_core / ac) * s * s * s
                pe = float(self.f_core * ac / 4.0 * np.sum(s ** 4))
            elif len(c["ff"]):
                k = c["ff"]
                rr = rf[k]
                s = np.maximum(1.0 - rr * rr / (ac * ac), 0.0)
                coef[k] += (2.0 * self.f_core / ac) * s * s * s
                pe = float(self.f_core * ac / 4.0 * np.sum(s ** 4))
        accumulate(state.f, i, j, dr * coef[:, None])
        return pe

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
                     wall_pressure="extrapolate", wall_velocity="mirror", members_in_density=True,
                     wall_self_density=None):
    """Readable O(N^2) loops computing what :class:`SPHForce` computes (teaching reference).

    Returns ``(F, rho, p)``: forces on every particle, densities and pressures (fluid and wall
    entries meaningful).  Pairs of two fixed particles are skipped, as in the neighbour list.
    """
    n = len(x)

    def dist(a, b):
        d = box.displacement(np.array(x[a] - x[b], dtype=float))
        return d, float(np.hypot(d[0], d[1]))

    def psi(r):
        return 5.0 / (np.pi * h * h) * (1 + 3 * r / h) * (1 - r / h) ** 3 if r < h else 0.0

    def density_partner(a, b):
        ka, kb = kind[a], kind[b]
        if ka == WALL and kb == WALL:
            return False
        if PROPPANT in (ka, kb):
            return members_in_density and FLUID in (ka, kb)
        return True

    rho = np.full(n, m * 5.0 / (np.pi * h * h))
    for a in range(n):
        for b in range(a + 1, n):
            if density_partner(a, b):
                _, r = dist(a, b)
                rho[a] += m * psi(r)
                rho[b] += m * psi(r)
    p = np.array([B * ((rho[a] / rho0) ** gamma - 1.0) for a in range(n)])
    vel = np.array(v, dtype=float).copy()
    for wl in range(n):
        if kind[wl] != WALL:
            continue
        if wall_pressure == "rho0":
            rho[wl], p[wl] = rho0, 0.0
        elif wall_pressure == "summed":
            rho[wl] += wall_self_density[wl]
            p[wl] = B * ((rho[wl] / rho0) ** gamma - 1.0)
        wsum, psum, vsum = 0.0, 0.0, np.zeros(2)
        for f in range(n):
            if kind[f] == FLUID:
                _, r = dist(wl, f)
                wsum += psi(r)
                psum += p[f] * psi(r)
                vsum += np.asarray(v[f]) * psi(r)
        if wall_pressure == "extrapolate":
            p[wl] = psum / wsum if wsum > 0 else 0.0
            rho[wl] = rho0 * max(1.0 + p[wl] / B, 1e-12) ** (1.0 / gamma)
        vel[wl] = -vsum / wsum if (wall_velocity == "mirror" and wsum > 0) else 0.0
    F = np.zeros((n, 2))
    for a in range(n):
        for b in range(a + 1, n):
            if kind[a] not in (FLUID, WALL) or kind[b] not in (FLUID, WALL) or (kind[a] == WALL and kind[b] == WALL):
                continue
            d, r = dist(a, b)
            if r >= h:
                continue
            dpsi = -12.0 * 5.0 / (np.pi * h * h) * (r / h) / h * (1 - r / h) ** 2
            S = -16.0 * nu / (rho[a] + rho[b]) * np.dot(vel[a] - vel[b], d) / (r * r + eps_a2)
            fmag = -m * m * (p[a] / rho[a] ** 2 + p[b] / rho[b] ** 2 + S) * dpsi  # along e_ab
            if f_core and kind[a] == FLUID and kind[b] == FLUID and r < a_core:
                fmag += 2.0 * f_core * (r / a_core) * (1 - r * r / a_core ** 2) ** 3
            F[a] += fmag * d / r
            F[b] -= fmag * d / r
    return F, rho, p
