"""The ``pd`` method: particle dynamics with multisphere proppant (section 3.1).

A scene becomes: the channel lattice (spacing a0 = 0.98 a, two fixed wall rows each side),
multisphere disks (members a apart, figure 1) at random non-overlapping places, the spline force
(14) between fluid, walls and members, a purely repulsive contact between solids, leap-frog for
fluid and rigid bodies (15), the stripe thermostat (16), the body force renormalised by (33), and
the start profile (9) plus random velocities of speed v0.  Parameters: :mod:`refsim_pd.params`.
"""
from __future__ import annotations

import math

import numpy as np


from refsim.channel import build_channel, check_disk_radius, set_flow_profile
from refsim.forces import SplineForce
from refsim.interfaces import Method, RunInfo
from refsim.scene import SceneError
from refsim.simulation import LeapFrog, Simulation
from refsim.state import FLUID, PROPPANT, WALL
from refsim.theory import start_relative_viscosity
from refsim.thermostat import StripeBerendsen

from . import params as P
from .cost import COST_MODEL

#: Allowed centre-gap overlap of two disks (2R - distance), in units of a, before the divergence
#: watch stops a run.  The outer rings are chains of members about a apart, so two disks interlock
#: to a gap of -0.13 a at zero force, and the fluid pressure (a depletion force of a few f once no
#: fluid fits between two disks) presses members to ~0.88 a: gaps down to -0.36 a are measured at
#: c = 0.3.  Beyond -0.6 a a member would have to come within ~0.7 a of another (force ~ 100 f).
OVERLAP_TOLERANCE = 0.6
#: Fixed cut (in R) of the lattice sites around a disk, used only by :func:`build_periodic`; the
#: channel scenes remove an exact count instead (:data:`DISPLACED_GAP_OVER_A`).  A cut at R removes
#: ~1 site per disk more than the pi R_ex^2, R_ex = R - (0.08-0.14) a, a disk displaces: at
#: R/a = 1.96, c = 0.15 the bulk was 1.4-2.1 % too dilute, and this fluid's viscosity falls
#: ~4-7 % per % of density, which gave mu_rel(0.05) < 1.
EXCLUSION_OVER_R = 1.0
#: Radius R_ex = R - DISPLACED_GAP_OVER_A a of the bulk fluid an equilibrated disk displaces.  The
#: fluid sites removed for the disks are the n_p pi R_ex^2 / a0^2 lattice sites nearest to a disk
#: centre (``build_channel(displaced_gap=...)``), an exact count, not a cut at a fixed radius: the number of
#: lattice sites inside a fixed radius scatters by ~1 site per disk with the disk's lattice offset.
#: Measured at N = 1600, R/a = 1.96, c = 0.15 (seed 1, 2; bulk = > R + 2.5 a from disks, > 3 a from
#: walls; pure fluid 0.4645 / a^2 ...): cut at R: bulk 0.4580, 0.4546 (-1.4 %, -2.1 %) and
#: mu = 1.715, 1.583; cut at 0.95 R: 0.4626, 0.4577 and mu = 1.808, 1.731 (c = 0: 1.48-1.63).
DISPLACED_GAP_OVER_A = 0.12
#: Overlap relaxation: largest remaining force (in f; the lattice forces are ~0.15 f) and step (in a).
RELAX_FMAX, RELAX_STEP = 1.0, 0.02


def pd_forces(p: P.PDParameters, with_proppant: bool, walls: bool = True) -> list:
    """Force models of a PD scene.

    The spline force (14) with cut-off 2.1 a acts fluid-fluid, fluid-wall and fluid-proppant
    member.  Solid-solid contacts (members of different bodies, members and wall particles)
    use (14) truncated at r = a, where the force vanishes: purely repulsive, as section 3.2
    prescribes for proppant-proppant, so disks neither overlap, enter a wall, nor stick to one.
    """
    kinds = [(FLUID, FLUID)] + ([(FLUID, WALL)] if walls else []) + ([(FLUID, PROPPANT)] if with_proppant else [])
    forces = [SplineForce(p.a, p.f, p.a_cut, kinds=tuple(kinds))]
    if with_proppant:
        contact = [(PROPPANT, PROPPANT)] + ([(PROPPANT, WALL)] if walls else [])
        forces.append(SplineForce(p.a, p.f, p.a, kinds=tuple(contact)))
    return forces


def thermal_velocities(n: int, v0: float, rng: np.random.Generator) -> np.ndarray:
    """``n`` velocities of magnitude ``v0`` in uniformly random directions, net momentum removed.

    The paper's "uniformly distributed random velocities" (section 4) are read as uniform
    directions with a fixed speed v0 = 0.14 v_s, giving exactly m v0^2 / 2 per particle before
    the mean (a 1/n correction) is subtracted.
    """
    phi = rng.uniform(0.0, 2 * np.pi, n)
    v = v0 * np.column_stack([np.cos(phi), np.sin(phi)])
    if n:
        v -= v.mean(axis=0)
    return v


def relax_overlaps(sim, fmax: float, step: float, max_iter: int = 1000) -> int:
    """Steepest descent of the free particles (walls and bodies held) until no force exceeds ``fmax``.

    Each iteration moves particle i by ``step F_i / max(|F_i|, fmax)`` (at most ``step``); the body
    force is switched off meanwhile.  Returns the number of iterations.  Used once at the start to
    remove the overlaps of lattice sites with disk members.
    """
    st, box = sim.state, sim.box
    free = np.nonzero(st.free)[0]
    g, sim.body_force = sim.body_force, 0.0
    try:
        for it in range(max_iter):
            sim.compute_forces()
            F = st.f[free]
            Fm = np.hypot(F[:, 0], F[:, 1])
            if Fm.max(initial=0.0) <= fmax:
                break
            st.x[free] += F * (step / np.maximum(Fm, fmax))[:, None]
            box.wrap(st.x)
    finally:
        sim.body_force, sim.needs_forces = g, True
    return it


def relaxation_time(w: float, mu: float, rho: float) -> float:
    """Slowest viscous relaxation time w^2 / (pi^2 nu) of channel flow, nu = mu / rho."""
    return w * w * rho / (math.pi ** 2 * mu)


class PDMethod(Method):
    """Particle dynamics (section 3.1): spline fluid (14), multisphere disks (15), stripe thermostat (16)."""

    name = "pd"
    description = "particle dynamics: spline-potential fluid, multisphere proppant, stripe Berendsen thermostat"
    label, color = "PD", "tab:blue"
    cost_model = COST_MODEL

    def validate(self, scene) -> None:
        p = P.pd_parameters(scene.n_particles, dt=scene.dt, dt_factor=scene.dt_factor)
        limit = P.DT_MAX_OVER_TSTAR * p.t_star
        if p.dt > limit * (1 + 1e-12):
            field = "dt_factor" if scene.dt_factor is not None else "dt"
            value = scene.dt_factor if scene.dt_factor is not None else scene.dt
            raise SceneError(field, value, f"a time step at most {P.DT_MAX_OVER_TSTAR} t* = {limit:.4g} "
                             f"(t* = {p.t_star:.4g} at N = {p.n}); leap-frog on the PD fluid blows up at "
                             f"0.025 t* at kT = 1.5 D and at 0.0175 t* when 1.5 times hotter")
        check_disk_radius(scene, math.isqrt(p.n) * p.a0, p.a)

    def build(self, scene, rng):
        self.validate(scene)
        p = P.pd_parameters(scene.n_particles, dt=scene.dt, dt_factor=scene.dt_factor, body_force=scene.body_force)
        ch = build_channel(n_particles=p.n, concentration=scene.concentration, spacing=p.a0, member_spacing=p.a,
                           mass=p.m, rng=rng, radius_ratio=scene.radius_ratio, density_ratio=scene.density_ratio,
                           proppant=scene.proppant, displaced_gap=DISPLACED_GAP_OVER_A * p.a)
        st, w = ch.state, ch.w
        has_bodies = ch.bodies is not None
        # initial stream profile (9), n = 1, of the pure fluid (or the suspension's, fit34/einstein)
        f_p = ch.rho_f * p.g0
        v_max = f_p * w * w / (8 * p.mu) if p.g0 > 0 else 0.0
        if scene.init == "suspension":
            v_max /= start_relative_viscosity(scene, ch.concentration)
        elif scene.init == "rest":
            v_max = 0.0
        if v_max:
            set_flow_profile(ch, v_max)
        fl = np.nonzero(st.kind == FLUID)[0]
        st.v[fl] += thermal_velocities(len(fl), p.v0, rng)

        g = p.g0 * ch.rho_f / ch.rho_s                                  # (33): rho_s g = rho_f g0
        thermo = StripeBerendsen(kT=p.kT, width=p.stripe, layer=p.a_cut, y_lo=0.0, y_hi=w, dt=p.dt)
        tau = relaxation_time(w, p.mu, ch.rho_f)
        # shortest sensible run: 3 relaxation times tau for every start.  From rest, or from the fluid
        # profile at c > 0 (off by mu_rel), the slowest mode must decay: at 1 tau the centre-of-mass
        # velocity of c = 0.15 was measured still 5 % above its plateau, at 3 tau the remaining bias is
        # < 1 %.  At c = 0 the start profile is only as good as the estimate mu_pd of (25): 0.5 tau
        # left mu0 4.6 % high at N = 1600 (1.595 +- 0.026 against 1.525 +- 0.019 after 5 tau), which
        # biased every mu_rel of the sweep low by as much.  The "suspension" start is only as close as
        # fit (34) is to the PD suspension: it gets the same 3 tau.
        min_time = 3.0 * tau
        # centre-of-mass samples every 4 steps (0.05 t*): the series' integrated autocorrelation time is
        # 40-110 time units (~1000 steps) at N = 1600, so denser samples add cost and no information
        info = RunInfo(
            channel_width=w,
            channel_width_definition=("w = n a0: n fluid lattice rows of spacing a0, the walls' inner rows "
                                      "at y = -a0/2 and w + a0/2"),
            f_p=f_p, density=ch.rho_s, concentration=ch.concentration, n_proppant=ch.n_proppant,
            default_max_time=8.0 * tau, min_time=min_time, sample_every=4, profile_every=5,
            y_bounds=ch.y_bounds, overlap_tolerance=OVERLAP_TOLERANCE * p.a, relaxation_time=tau,
            speed_limit=5.0 * p.v_s,
            parameters=dict(p.as_dict(), g=g, rho_f=ch.rho_f, rho_s=ch.rho_s, R=ch.radius, m_p=ch.m_p,
                            R_over_a=ch.radius / p.a, n_fluid=ch.n_fluid, v_max_init=v_max,
                            mu_ref=P.MU_REF, mu_ref_err=P.MU_REF_ERR, N0=P.N0, thermostat=thermo.name,
                            thermostat_stripe=p.stripe, thermostat_layer=p.a_cut),
        )
        sim = Simulation(st, ch.box, pd_forces(p, has_bodies), LeapFrog(p.dt), thermostat=thermo,
                         bodies=ch.bodies, body_force=g, skin=p.skin, rng=rng, info=info)
        if has_bodies:
            sim.info.parameters["relax_iterations"] = relax_overlaps(sim, fmax=RELAX_FMAX * p.f, step=RELAX_STEP * p.a)
        return sim


def build_periodic(n_particles: int, rng: np.random.Generator, *, proppant=None, radius_ratio: float = 0.05,
                   dt_factor: float = P.DT_OVER_TSTAR, v0: float | None = None) -> Simulation:
    """A fully periodic PD box (no walls, no body force, no thermostat) for conservation tests.

    The fluid lattice and disks are those of a channel scene of ``n_particles`` (disk centres
    ``proppant`` given explicitly, or none); fluid particles get random velocities of magnitude
    ``v0`` (default 0.14 v_s) with the net momentum removed.
    """
    p = P.pd_parameters(n_particles, dt_factor=dt_factor)
    R = radius_ratio * math.isqrt(p.n) * p.a0
    ch = build_channel(n_particles=p.n, concentration=0.0, spacing=p.a0, member_spacing=p.a, mass=p.m, rng=rng,
                       radius_ratio=radius_ratio, proppant=[] if proppant is None else proppant,
                       exclusion=R * EXCLUSION_OVER_R, periodic_y=True)
    fl = np.nonzero(ch.state.kind == FLUID)[0]
    ch.state.v[fl] = thermal_velocities(len(fl), p.v0 if v0 is None else v0, rng)
    sim = Simulation(ch.state, ch.box, pd_forces(p, ch.bodies is not None, walls=False), LeapFrog(p.dt),
                     bodies=ch.bodies, skin=p.skin, rng=rng,
                     info=RunInfo(channel_width=ch.w, f_p=0.0, density=ch.rho_s, concentration=ch.concentration,
                                  n_proppant=ch.n_proppant, default_max_time=1.0, min_time=0.0,
                                  y_bounds=(ch.box.y_lo, ch.box.y_hi), relaxation_time=None,
                                  speed_limit=5.0 * p.v_s, parameters=p.as_dict()))
    if ch.bodies is not None:
        relax_overlaps(sim, fmax=RELAX_FMAX * p.f, step=RELAX_STEP * p.a)
    return sim
