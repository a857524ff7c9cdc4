"""The ``sph`` method: assemble a channel scene of section 4 as an SPH simulation (section 3.2).

Pieces (only what the scene needs):

- :class:`refsim_sph.force.SPHForce`: density (17) with the Lucy kernel (18), pressure and
  viscous term (19), core potential (20) between fluid particles; walls are the two fixed rows
  of each side, in the density sum, the pressure and the viscous term (extrapolated pressure,
  mirrored velocity: the no-slip plane is ``y = 0, w``);
- at c > 0: the core's rigid multisphere disks (15) moved by the leap-frog.  Their members are
  SPH boundary particles like the walls (``members="boundary"``: density, pressure and no-slip
  viscous coupling, the forces summed on the disk), and the spline force (14) (``a`` = spacing,
  ``f`` scaled by (22)) truncated at ``r = a`` acts between members and fluid or walls, and
  between members of different disks (purely repulsive, as the paper says for proppant pairs);
  plus the equilibration of section 4 (:mod:`refsim_sph.equilibrate`, cached on disk);
- no thermostat: SPH is isothermal.

Departures from a literal reading of the paper, each measured (numbers in the docstrings of
:mod:`refsim_sph.params` and :mod:`refsim_sph.force`, and in the report of issue 4):

1. proppant couples to the fluid through SPH boundary particles, and (14) is purely repulsive:
   the paper's "(14) only", with the attractive well of PD's cut-off 2.1 a, glues the SPH
   fluid (no thermal motion) to the disks and the disks together (mu_rel(0.15) = 3.1-3.6 and a
   plug-like profile at N = 2500);
2. the viscous term is divided by the local shear factor (``shear_correction``): on the square
   lattice (19) gives 0.88-0.97 nu depending on how the rows are registered (mu_eff 6 % off at
   c = 0); corrected, mu_eff is within 0.1 %;
3. the equilibration ends at 0.01 K as in section 4, but the run starts with ``rho0`` re-solved
   for a mean pressure ``p_run = 0``: a background pressure makes sliding lattice rows pin each
   other (centre-line error 1.8 % in steady state, 10 % during the start-up at 0.01 K);
4. the prescribed fluid property is the dynamic viscosity ``mu_f = nu rho_f`` (``rho_f = m / a0^2
   = 1``).  Around the disks the lattice loses a little more than the disk's share of sites
   (fluid sites are kept ``R + 0.3 a`` from a centre), so after the equilibration the fluid's
   mean SPH density is below ``rho_f`` (about 4 % at N = 2500, c = 0.15; 1 % at N = 4e4); the
   kinematic viscosity of (19) is ``mu_f / rho_mean`` so that every suspension is made of the
   same fluid (``parameters["nu_sph"]``; at c = 0 it differs from ``nu`` by 3e-4).
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

import refsim.theory as theory
from refsim.channel import build_channel, check_disk_radius, set_flow_profile
from refsim.forces import SplineForce
from refsim.interfaces import Method, RunInfo
from refsim.scene import TRANSIENT_PER_RTOL, SceneError
from refsim.simulation import LeapFrog, Simulation
from refsim.state import FLUID, PROPPANT, WALL

from . import params as P
from .cost import COST_MODEL
from .equilibrate import equilibrated
from .force import SPHForce
from .params import SKIN, rho0_for_pressure

#: steps between checks of the local stability bound with proppant (Simulation.stability): a gap
#: closes over hundreds of steps, a check costs about a fifth of a step
STABILITY_EVERY = 5
#: the default step with proppant keeps every particle's local leap-frog number
#: ``S = 2 gamma dt + omega^2 dt^2`` (Simulation.stability) at most this on the start
#: configuration (the ``local`` entry of the limits).  Where the viscous limit sets dt (N >~ 1.4e4)
#: fluid touching two members sits above the sub-step threshold 3.2 from the start: at N = 4e4,
#: c = 0.3 the worst S was 3.29 at the start and 3.32-3.42 (median 3.34) over the next 1000 steps,
#: so the whole system took 2 sub-steps throughout, twice the work for 10 % too large a step.  At
#: 3.0 the start leaves 7 % for the configuration to stiffen before sub-steps are needed again.
LOCAL_TARGET = 3.0
#: thermal-like random velocities v0 / v_s of (32); 0 switches them off (see ``SPHMethod``)
V0_OVER_VS = 0.0


def make_forces(par: P.SPHParameters, rho0: float, proppant: bool, bodies=None, **sph_options):
    """The force models of a scene: SPH (+ spline proppant-fluid and proppant-proppant at c > 0).

    ``bodies`` (the scene's RigidBodies) is handed to the SPH force for the rotation term of the
    mirrored member velocities."""
    opts = dict(sph_options)
    if not proppant:
        opts["members"] = "none"
    sph = SPHForce(m=par.m, h=par.a_cut, rho0=rho0, B=par.B, gamma=par.gamma, nu=par.nu,
                   eps_a2=par.eps_a2, f_core=par.f_core, a_core=par.a_core, **opts)
    sph.bodies = bodies
    if par.power_law:
        sph.power_law = {"n": par.behavior_index, "M": par.consistency, "gamma_0": par.shear_floor,
                         "mu_max": par.mu_max}
    forces = [sph]
    if proppant:
        contact = ((FLUID, PROPPANT), (PROPPANT, WALL))
        if par.spline_cutoff <= par.a:      # one truncated (14) for every proppant contact
            forces.append(SplineForce(a=par.a, f=par.f, cutoff=par.a,
                                      kinds=contact + ((PROPPANT, PROPPANT),)))
        else:
            forces.append(SplineForce(a=par.a, f=par.f, cutoff=par.spline_cutoff, kinds=contact))
            forces.append(SplineForce(a=par.a, f=par.f, cutoff=par.a, kinds=((PROPPANT, PROPPANT),)))
    return forces


class SPHMethod(Method):
    """Smoothed particle hydrodynamics of section 3.2 with the parameters (30), (32).

    Time step: ``scene.dt``, or ``scene.dt_factor * t*`` (0.02 is the paper's), or by default
    the smallest stability limit of :func:`refsim_sph.params.dt_limits` (sound CFL
    ``0.4 h_eff / v_s``, viscous ``0.1 h_eff^2 / nu``, body force, and ``0.1 t*`` for the
    proppant contacts) times :attr:`SAFETY` = 1.  A step above the smallest limit is refused.
    The limits carry their own margin: measured at N = 1600 with proppant, runs are stable at
    1.25 times the sound limit (CFL 0.5) and diverge near 1.9 times it (CFL 0.75).  The default is
    0.074 t* up to N ~ 1.4e4, where the viscous limit takes over (0.043 t* at N = 4e4): 2.2-3.7
    times the paper's 0.02 t*, which is available as ``dt_factor = 0.02``.  With proppant the
    run also checks the local bound ``2 gamma dt + omega^2 dt^2 <= 3.2`` of every fluid
    particle every :data:`STABILITY_EVERY` steps and sub-steps while it is crossed
    (:meth:`refsim.simulation.Simulation.stability`): fluid squeezed between two disks is
    damped (mirrored member velocities) and held (contacts (14)) more stiffly than the global
    limits assume, which diverged N = 1e4 and 4e4 runs at c = 0.3.

    Start: ``init="poiseuille"`` gives fluid and disks the pure-fluid profile (9), n = 1,
    ``v_max = g0 w^2 / (8 nu)``; ``"suspension"`` divides ``v_max`` by the relative viscosity of
    ``scene.viscosity_model`` (fit (34) or Einstein (1)); ``"rest"`` starts from rest.  The
    random velocities ``v0 = 0.01 v_s`` of (32) are not added (``V0_OVER_VS = 0``): the viscous
    term damps them in ``h^2 / nu ~ 1`` time unit, long before anything is measured; they do
    not break up the lattice (measured: the start-up error at c = 0 is unchanged with them), and
    at c = 0 they would only add noise to the exact start.
    """

    name = "sph"
    description = "smoothed particle hydrodynamics (17)-(20), Lucy kernel, parameters (30), (32)"
    carriers = ("newtonian", "power-law")
    label, color = "SPH", "tab:red"
    cost_model = COST_MODEL
    #: default dt = SAFETY * smallest stability limit
    SAFETY = 1.0
    #: keyword options of SPHForce (wall treatment); see refsim_sph.force
    sph_options: dict = {"shear_correction": True, "members": "boundary"}

    # ------------------------------------------------------------------ scene -> numbers
    @staticmethod
    def parameters(scene) -> dict:
        """:func:`refsim_sph.params.sph_parameters`, plus :func:`~refsim_sph.params.power_law_parameters`
        for a power-law carrier."""
        par = P.sph_parameters(scene.n_particles, scene.body_force)
        if scene.carrier == "power-law":
            w = int(round(math.sqrt(scene.n_particles))) * par.a
            par = replace(par, **P.power_law_parameters(par, w, scene.behavior_index, scene.consistency))
        return par

    @staticmethod
    def v_max(scene, par, w) -> float:
        """Start centre-line velocity for ``scene.init``."""
        if scene.init == "rest":
            return 0.0
        if par.power_law:                   # power-law carrier: (9) with its n and M
            vm = float(theory.v_max(par.rho_nominal * par.g0, w, par.consistency, par.behavior_index)) \
                if par.g0 > 0 else 0.0
        else:
            vm = par.g0 * w * w / (8.0 * par.nu)
        if scene.init == "suspension" and scene.concentration > 0:
            vm /= theory.start_relative_viscosity(scene, scene.concentration)
        return vm

    #: relative mismatch of the start profile bounded for ``start_mu_rel`` (a value measured at a
    #: coarser R/a): mu_rel moved by 4-20 % between R/a = 2 and 5 at c = 0.15-0.3, and by less
    #: with each further doubling of R/a
    START_MISMATCH = 0.15
    #: relative distance of the discrete steady state from (9) for a power-law carrier, bounding the
    #: transient from the exact start (measured at N = 900 from rest: v_av 1.5 % below (10) at
    #: n = 0.5, 0.6 % above at n = 1.4)
    POWER_LAW_MISMATCH = 0.03
    @classmethod
    def transient_allowance(cls, scene) -> float:
        """Relative size of the start-up transient left at ``min_time``: ``rtol / 4``, so it cannot
        matter against the error bar, and a loose rtol does not pay for a tight one's wait."""
        return TRANSIENT_PER_RTOL * float(scene.rtol)   # the run's own rule (refsim.scene)

    @classmethod
    def run_times(cls, scene, tau: float, proppant: bool) -> tuple[float, float]:
        """``(min_time, default_max_time)`` from the viscous time ``tau = w^2 / (pi^2 nu)``.

        The slowest mode of the start-up decays as ``exp(-t / tau_s)``, ``tau_s = tau / (mu_s / mu)``
        the suspension's viscous time; its initial relative size ``A0`` is ~1 from rest,
        ``mu_s / mu - 1`` from the pure-fluid profile, ~c from the ``suspension`` profile of (34) and
        :attr:`START_MISMATCH` from one of a measured ``start_mu_rel``, so
        ``min_time = tau_s ln(A0 / (rtol / 4))`` (:meth:`transient_allowance`).  Both are bounded on the safe side: ``mu_s / mu``
        by the 2D Einstein line (1) for ``tau_s`` (the measured SPH mu_rel lies above it at every c:
        a longer wait) and by fit (34) for ``A0`` (measured at N = 1600: v_av falls from the
        Poiseuille start by a factor 1.58 at c = 0.15 and 1.85-2.0 at c = 0.3, decay times 620-700
        and ~500, against tau_s = 660 and 540 here).  From the exact profile at c = 0 there is no
        transient to wait for and ``min_time = tau / 4``.  ``default_max_time = min_time + 3 tau_s``
        leaves three viscous times to average over.
        """
        c = scene.concentration if proppant else 0.0
        if scene.init == "rest":
            a0 = 1.0
        elif scene.init == "suspension":
            a0 = cls.START_MISMATCH if scene.start_mu_rel is not None and c > 0 else min(1.0, c)
        else:
            a0 = float(theory.fit34(c)) - 1.0
        if scene.carrier == "power-law" and scene.init != "rest":
            a0 = max(a0, cls.POWER_LAW_MISMATCH)
        tau_s = _decay_time(tau, c)
        left = cls.transient_allowance(scene)
        t_min = tau_s * max(0.25, math.log(a0 / left)) if a0 > left else 0.25 * tau
        return t_min, t_min + 3.0 * tau_s

    def time_step(self, scene, par=None) -> tuple[float, dict]:
        """``(dt, limits)`` for ``scene``; raises SceneError if a given dt exceeds the limits."""
        par = par or self.parameters(scene)
        n_side = int(round(math.sqrt(scene.n_particles)))
        w = n_side * par.a
        vmax = max(self.v_max(scene.replace(init="poiseuille", start_mu_rel=None), par, w), 0.0)
        lim = P.dt_limits(par, proppant=scene.concentration > 0 or bool(scene.proppant), v_max=vmax)
        dt_max = min(lim.values())
        if scene.dt is not None:
            dt, field, value = scene.dt, "dt", scene.dt
        elif scene.dt_factor is not None:
            dt, field, value = scene.dt_factor * par.t_star, "dt_factor", scene.dt_factor
        else:
            return self.SAFETY * dt_max, lim
        if dt > dt_max * (1 + 1e-12):
            desc = ", ".join(f"{k} {v:.4g}" for k, v in lim.items())
            allowed = (f"dt <= {dt_max:.4g} (= {dt_max / par.t_star:.4g} t*, t* = {par.t_star:.4g}) at "
                       f"N = {scene.n_particles}; limits: {desc}")
            raise SceneError(field, value, allowed)
        return float(dt), lim

    def validate(self, scene) -> None:
        par = self.parameters(scene)
        self.time_step(scene, par)
        n_side = int(round(math.sqrt(scene.n_particles)))
        w = n_side * par.a
        check_disk_radius(scene, w, par.a)
        mach = self.v_max(scene.replace(init="poiseuille"), par, w) / par.v_s
        if mach > 0.3:
            raise SceneError("body_force", scene.body_force,
                             f"a Mach number v_max / v_s <= 0.3 (weakly compressible SPH); got {mach:.3g}")

    # ------------------------------------------------------------------ build
    def build(self, scene, rng):
        self.validate(scene)
        par = self.parameters(scene)
        dt, lim = self.time_step(scene, par)
        ch = build_channel(n_particles=scene.n_particles, concentration=scene.concentration, spacing=par.a,
                           member_spacing=par.a, mass=par.m, rng=rng, radius_ratio=scene.radius_ratio,
                           density_ratio=scene.density_ratio, proppant=scene.proppant)
        has_p = ch.bodies is not None
        forces = make_forces(par, par.rho_nominal, has_p, bodies=ch.bodies, **self.sph_options)
        sph = forces[0]
        sph.prepare(ch.state, ch.box)
        info_eq = {}
        if has_p:
            info_eq = equilibrated(ch, forces, par, scene, dt_max=min(lim.values()),
                                   sph_options=self.sph_options)
            sph.rho0 = info_eq["rho0"]
        g = par.g0 * ch.rho_f / ch.rho_s
        st = ch.state
        st.v[:] = 0.0
        sim = Simulation(st, ch.box, forces, LeapFrog(dt), bodies=ch.bodies, body_force=g,
                         skin=SKIN * par.a, rng=rng)
        sim.compute_forces()
        rho_fl = sph.rho[st.kind == FLUID]
        sph.rho0 = rho0_for_pressure(rho_fl, par.B, par.gamma, par.p_run)
        rho_mean = float(np.mean(rho_fl))
        sph.nu = par.mu0 / rho_mean
        sim.needs_forces = True
        w = ch.w
        vm = self.v_max(scene, par, w)
        if vm:
            set_flow_profile(ch, vm, par.behavior_index if par.power_law else 1.0)
        if V0_OVER_VS:
            fl = np.nonzero(st.kind == FLUID)[0]
            st.v[fl] += rng.uniform(-1, 1, (len(fl), 2)) * V0_OVER_VS * par.v_s
        # fluid between disks (or of a power-law carrier's local viscosity) is damped and held more
        # stiffly than dt_limits assume: the local leap-frog bound (Simulation.stability) is watched
        local_bound = has_p or par.power_law
        if local_bound and scene.dt is None and scene.dt_factor is None:
            # the default step also obeys the local bound of the start configuration (LOCAL_TARGET)
            lim = dict(lim, local=sim.stable_step(LOCAL_TARGET))
            if lim["local"] < dt:
                dt = lim["local"]
                sim.integrator.dt = dt
        tau = P.viscous_time(par, w)
        t_min, t_max = self.run_times(scene, tau, has_p)
        par_out = par.as_dict()
        par_out.update({("eq_rho0" if k == "rho0" else k): v for k, v in info_eq.items()})
        par_out.update(dt=dt, dt_limits=lim, rho0=sph.rho0, rho_fluid_mean=rho_mean, nu_sph=sph.nu, g=g,
                       v_max_start=vm, viscous_time=tau, wall_pressure=sph.wall_pressure,
                       wall_velocity=sph.wall_velocity,
                       members=sph.members, shear_correction=sph.shear_correction, skin=SKIN * par.a,
                       reynolds=ch.rho_f ** 2 * par.g0 * w ** 3 / (8 * par.mu0 ** 2),
                       mach=self.v_max(scene.replace(init="poiseuille"), par, w) / par.v_s)
        sim.set_info(RunInfo(
            channel_width=w,
            channel_width_definition=("w = n a0, the planes half a spacing outside the outer fluid rows "
                                      "(midway between the last fluid row and the first wall row); the "
                                      "mirrored wall velocities put the SPH no-slip condition there"),
            f_p=ch.rho_f * par.g0, density=ch.rho_s, concentration=ch.concentration,
            n_proppant=ch.n_proppant, default_max_time=t_max, min_time=t_min, sample_every=1, profile_every=5,
            # the fluid alone is deterministic and laminar: no fluctuating slow mode to sample
            relaxation_time=_decay_time(tau, ch.concentration) if ch.bodies is not None else None,
            y_bounds=ch.y_bounds, overlap_tolerance=0.5 * par.a, parameters=par_out,
            speed_limit=5.0 * par.v_s,
            # the local stability bound: checked every few steps, sub-stepping where it is crossed
            stability_every=STABILITY_EVERY if local_bound else 0,
        ))
        return sim


def _decay_time(tau, c):
    """Decay time of the suspension's slowest mode, bounded from above: ``tau / (1 + 2c)``."""
    return tau / float(theory.einstein(c))

