"""The run loop shared by every particle method: pairs -> forces -> integrate -> thermostat -> observe.

Size: the step loop and its divergence watch, which must see every sub-step; together on purpose.
"""
from __future__ import annotations

import math

import numpy as np

from .box import Box
from .interfaces import ForceModel, Integrator, Thermostat
from .pairs import NeighbourList, as_slice
from .rigid import RigidBodies
from .state import ParticleState


#: the sub-step count keeps ``2 gamma dt + omega^2 dt^2`` of every particle at or below this
#: (the leap-frog bound is 4; measured at N = 4e4, c = 0.3: bulk SPH fluid at 2.2-2.7, a fluid
#: particle in a gap between two disks at 4.3, which diverges within 35 steps)
STABILITY_TARGET = 3.2
#: more sub-steps than this are refused (a contact squeezed beyond what any step resolves)
MAX_SUBSTEPS = 16


def stiffness_hint(s: dict) -> str:
    """The 'likely cause' of a local instability, from :meth:`Simulation.stability`."""
    return (f"particle {s['particle']}: 2 gamma dt + (omega dt)^2 = {s['S']:.3g} along {s['direction']} "
            f"(viscous damping gamma dt = {s['gamma_dt']:.3g}, contact stiffness omega dt = "
            f"{s['omega_dt']:.3g}) against the leap-frog bound 4: a stiffness the global time-step "
            f"limits do not see (e.g. fluid squeezed between two disks); lower dt")


class DivergenceError(RuntimeError):
    """A run became unphysical.  ``step``, ``cause`` and ``particles`` say when, why and who;
    the simulation has been put back to its last good state (``sim.step_count`` tells which)."""

    def __init__(self, step: int, cause: str, particles=(), hint: str = ""):
        self.step, self.cause, self.hint = step, cause, hint
        self.particles = [int(p) for p in list(particles)[:5]]
        who = f" (particles {self.particles})" if self.particles else ""
        msg = f"run diverged at step {step}: {cause}{who}"
        super().__init__(msg + (f"; likely cause: {hint}" if hint else ""))

    def __reduce__(self):  # picklable across process pools
        return (DivergenceError, (self.step, self.cause, self.particles, self.hint))


class LeapFrog(Integrator):
    """Leap-frog (kick-drift-kick, i.e. velocity Verlet) for free particles and rigid bodies.

    ``v(t+dt/2) = v(t) + dt/2 a(t)``, ``x(t+dt) = x(t) + dt v(t+dt/2)``,
    ``v(t+dt) = v(t+dt/2) + dt/2 a(t+dt)``; bodies follow eq. (15) with the same
    scheme for (position, velocity) and (angle, angular velocity).  Time reversible
    and symplectic for conservative forces; conserves linear momentum exactly and
    angular momentum exactly for central pair forces in an open box.
    """

    name = "leapfrog"

    def _kick(self, sim, h):
        st = sim.state
        free = sim.free_idx
        st.v[free] += st.f[free] * (h * sim.inv_mass)[:, None]
        if sim.bodies is not None:
            sim.bodies.kick(st.f, h)

    def step(self, sim) -> None:
        h = 0.5 * self.dt
        st = sim.state
        if sim.needs_forces:
            sim.compute_forces()
        self._kick(sim, h)
        free = sim.free_idx
        if isinstance(free, slice):
            st.x[free] += self.dt * st.v[free]
            sim.box.wrap(st.x[free])
        else:
            st.x[free] = sim.box.wrap(st.x[free] + self.dt * st.v[free])
        if sim.bodies is not None:
            sim.bodies.drift(self.dt, sim.box)
            sim.bodies.place(st, sim.box)
        sim.compute_forces()
        self._kick(sim, h)
        if sim.bodies is not None:
            sim.bodies.place(st, sim.box, positions=False)     # the kick changed velocities only


class Simulation:
    """A particle system with everything needed to advance it.

    Parameters
    ----------
    state : ParticleState
    box : Box
    forces : list of ForceModel
    integrator : Integrator
    thermostat : Thermostat or None
    bodies : RigidBodies or None
    body_force : float
        Body force per unit mass along x applied to every mobile particle: ``g`` of (15), for a
        suspension the renormalised ``g = g0 rho_f / rho_s`` of (33) (a scene's ``body_force`` is the
        fluid's ``g0``; ``Result.body_force`` reports this ``g``).
    skin : float
        Verlet skin of the neighbour list.
    rng : numpy.random.Generator
    info : RunInfo or None
        What the shared run loop needs to know (:class:`refsim.interfaces.RunInfo`); a method's
        ``build`` sets it, a simulation that is not a run (an equilibration, a test box) leaves it out.

    The divergence watch (:meth:`watch`) fires beyond :attr:`speed_limit`, for a mobile particle
    outside :attr:`y_bounds` and for two bodies overlapping by more than :attr:`overlap_tolerance`;
    the last two come from ``info`` when it is given.
    """

    #: derived from the scene by a method's build, not state: a checkpoint's value must equal the fresh
    #: build's (:mod:`refsim.checkpoint`); the clock, sub-steps, pairs and observers are state
    checkpoint_derived = ("body_force", "box", "y_bounds", "overlap_tolerance", "watch_every", "stability_every",
                          "speed_limit", "free_idx", "mobile_idx", "inv_mass")

    def __init__(self, state: ParticleState, box: Box, forces: list[ForceModel], integrator: Integrator,
                 thermostat: Thermostat | None = None, bodies: RigidBodies | None = None,
                 body_force: float = 0.0, skin: float = 0.0, rng: np.random.Generator | None = None,
                 info=None, finder: str = "kdtree"):
        self.state, self.box, self.forces = state, box, list(forces)
        self.integrator, self.thermostat, self.bodies = integrator, thermostat, bodies
        self.body_force = float(body_force)
        self.rng = rng if rng is not None else np.random.default_rng(0)
        #: the run's :class:`refsim.interfaces.RunInfo` (:meth:`set_info`); from it the band (lo, hi)
        #: mobile particles must stay in (None: the box) and the disk overlap the watch allows
        self.info, self.y_bounds, self.overlap_tolerance = None, None, None
        cutoff = max((fm.cutoff for fm in self.forces), default=1.0)
        self.nlist = NeighbourList(cutoff, skin, finder)
        self.step_count = 0
        self.time = 0.0
        self.potential_energy = 0.0
        self.needs_forces = True
        self.observers: list = []
        self.watch_every = 10
        #: every this many steps (0: never) compare the local stiffnesses the force models report
        #: (:meth:`stability`) with the leap-frog bound and choose :attr:`substeps`
        self.stability_every = 0
        #: sub-steps of ``dt / substeps`` per step (observers and the clock see whole steps)
        self.substeps = 1
        #: the divergence watch's speed limit (:attr:`refsim.interfaces.RunInfo.speed_limit`; a method
        #: written before it was on RunInfo sets this attribute in ``build``)
        self.speed_limit = np.inf
        if info is not None:
            self.set_info(info)
        self._last_good = None
        self.refresh_masks()

    def set_info(self, info) -> None:
        """Take ``info`` (a :class:`refsim.interfaces.RunInfo`) as this simulation's: the band mobile
        particles must stay in, the disk overlap, the speed limit and the stability interval the
        divergence watch and :meth:`stability` read come from it (a method that builds the simulation
        before it knows them, e.g. after an equilibration, calls this at the end of ``build``)."""
        self.info = info
        self.y_bounds = getattr(info, "y_bounds", None)
        self.overlap_tolerance = getattr(info, "overlap_tolerance", None)
        if getattr(info, "speed_limit", None) is not None:
            self.speed_limit = float(info.speed_limit)
        if getattr(info, "stability_every", 0):
            self.stability_every = int(info.stability_every)

    # --- bookkeeping -------------------------------------------------------------
    def refresh_masks(self) -> None:
        """Recompute cached index sets after the particle set changed."""
        st = self.state
        self.free_idx = as_slice(np.nonzero(st.free)[0])
        self.mobile_idx = as_slice(np.nonzero(st.mobile)[0])
        self.inv_mass = np.where(st.m > 0, 1.0 / np.where(st.m > 0, st.m, 1.0), 0.0)[self.free_idx]
        self.needs_forces = True
        self.nlist.pairs = None

    @property
    def dt(self) -> float:
        return self.integrator.dt

    def attach(self, observer, interval: int = 1) -> None:
        """Call ``observer(sim)`` after every ``interval``-th step."""
        if interval < 1:
            raise ValueError(f"observer interval must be >= 1, got {interval}")
        self.observers.append((observer, int(interval)))

    # --- physics -----------------------------------------------------------------
    def compute_forces(self) -> None:
        st = self.state
        pairs = self.nlist.update(st, self.box)
        st.f.fill(0.0)
        pe = 0.0
        for k, fm in enumerate(self.forces):
            sel = pairs.select(k, st.kind, fm.kinds)
            pe += fm.add_forces(st, pairs, sel)
        if self.body_force:
            st.f[self.mobile_idx, 0] += st.m[self.mobile_idx] * self.body_force
        self.potential_energy = pe
        self.needs_forces = False

    def local_rates(self) -> tuple[np.ndarray, np.ndarray]:
        """``(gamma, omega2)``, shape (n, 2): the damping rate and stiffness every force model gives
        each particle along x and y (:meth:`refsim.interfaces.ForceModel.local_rates`), summed."""
        st = self.state
        if self.needs_forces:
            self.compute_forces()
        pairs = self.nlist.pairs              # compute_forces updated them at the current positions,
        if pairs is None or not getattr(pairs, "geometry_valid", False):   # unless just restored
            pairs = self.nlist.update(st, self.box)
        gamma = np.zeros((st.n, 2))
        omega2 = np.zeros((st.n, 2))
        for k, fm in enumerate(self.forces):
            rates = fm.local_rates(st, pairs, pairs.select(k, st.kind, fm.kinds))
            if rates is None:
                continue
            g, w2 = rates
            if g is not None:
                gamma += g
            if w2 is not None:
                omega2 += w2
        np.maximum(omega2, 0.0, out=omega2)
        return gamma, omega2

    def stability(self, dt: float | None = None) -> dict:
        """Local leap-frog stability of the free particles at step ``dt`` (default the step's).

        Each force model reports the damping rate ``gamma`` and stiffness ``omega^2`` it gives
        each particle along x and y (:meth:`local_rates`); summed,
        the kick-drift-kick step of ``v' = -gamma v - omega^2 x`` is stable while
        ``S = 2 gamma dt + omega^2 dt^2 < 4`` (and ``gamma dt < 2``).  Returns the largest S, the
        particle and direction it belongs to, its two shares, and the number of sub-steps
        ``k`` that brings ``S(dt / k)`` to :data:`STABILITY_TARGET`.  A global limit such as
        a CFL number bounds these only for a regular neighbourhood: a fluid particle in a gap
        between two disks is both more damped and stiffer (see the SPH force's ``local_rates``).
        """
        dt = self.dt if dt is None else float(dt)
        gamma, omega2 = self.local_rates()
        S = 2.0 * gamma * dt + omega2 * dt * dt
        flat = int(np.argmax(S))
        i, d = divmod(flat, 2)
        g_dt, w2_dt2 = float(gamma[i, d] * dt), float(omega2[i, d] * dt * dt)
        # S(dt / k) = 2 g / k + w / k^2 <= T  <=>  k >= (g + sqrt(g^2 + T w)) / T, for every particle
        T = STABILITY_TARGET
        g, w = gamma * dt, omega2 * (dt * dt)
        need = float(np.max((g + np.sqrt(g * g + T * w)) / T))
        k = max(1, int(math.ceil(need * (1.0 - 1e-12)))) if math.isfinite(need) else MAX_SUBSTEPS + 1
        return {"S": float(S[i, d]), "particle": i, "direction": "xy"[d], "gamma_dt": g_dt,
                "omega_dt": float(np.sqrt(w2_dt2)), "substeps": k}

    def stable_step(self, target: float = STABILITY_TARGET) -> float:
        """The largest step at which every particle's ``S = 2 gamma dt + omega^2 dt^2`` of
        :meth:`stability` is at most ``target``: the local limit of today's configuration (``inf``
        where no force model reports rates).  Per particle, ``S(dt) = T`` at
        ``dt = T / (gamma + sqrt(gamma^2 + T omega^2))``."""
        if not math.isfinite(target):
            return math.inf
        gamma, omega2 = self.local_rates()
        den = float(np.max(gamma + np.sqrt(gamma * gamma + target * omega2)))
        return target / den if den > 0 else math.inf

    def _explain(self, hint: str) -> str:
        """The hint of a divergence, made precise where the last good state shows a local
        stiffness beyond the stable step (which limit was violated, by whom)."""
        try:
            s = self.stability(self.dt / self.substeps)
        except Exception:  # noqa: BLE001 - a diagnosis must not hide the divergence
            return hint
        return stiffness_hint(s) if s["S"] > STABILITY_TARGET else hint

    def update_substeps(self) -> None:
        """Choose :attr:`substeps` from :meth:`stability`; raise DivergenceError past
        :data:`MAX_SUBSTEPS` (a contact that no affordable step resolves)."""
        s = self.stability()
        if s["substeps"] > MAX_SUBSTEPS:
            raise DivergenceError(self.step_count, f"local stiffness needs {s['substeps']} sub-steps "
                                  f"(more than {MAX_SUBSTEPS})", [s["particle"]], stiffness_hint(s))
        self.substeps = s["substeps"]

    def _integrate(self) -> None:
        k = self.substeps
        if k <= 1:
            self.integrator.step(self)
            return
        dt = self.integrator.dt
        self.integrator.dt = dt / k
        try:
            for _ in range(k):
                self.integrator.step(self)
        finally:
            self.integrator.dt = dt

    def step(self) -> None:
        if self.stability_every and self.step_count % self.stability_every == 0:
            self.update_substeps()
        try:
            self._integrate()
        except FloatingPointError as exc:
            step = self.step_count + 1
            hint = "time step too large"
            if self._last_good is not None:
                self.restore(self._last_good)
                hint = self._explain(hint)
            raise DivergenceError(step, f"NaN or inf ({exc})", hint=hint) from None
        if self.thermostat is not None:
            self.thermostat.apply(self)
            if self.bodies is not None and self.thermostat.touches_bodies:
                self.bodies.place(self.state, self.box)
        self.step_count += 1
        self.time += self.dt
        if self.step_count % self.watch_every == 0:
            self.watch()
        for obs, every in self.observers:
            if self.step_count % every == 0:
                obs(self)

    def run(self, n_steps: int, callback=None, callback_every: int = 100, stop=None) -> None:
        """Advance ``n_steps`` steps, calling ``callback(sim)`` every ``callback_every`` steps;
        ``stop()``, asked after every step, ends the call early when true (a signal to the runner)."""
        for k in range(int(n_steps)):
            self.step()
            if callback is not None and (k + 1) % callback_every == 0:
                callback(self)
            if stop is not None and stop():
                return

    # --- diagnostics -------------------------------------------------------------
    def momentum(self) -> np.ndarray:
        """Total linear momentum of free particles and rigid bodies."""
        st = self.state
        p = (st.m[self.free_idx, None] * st.v[self.free_idx]).sum(axis=0)
        if self.bodies is not None:
            p = p + self.bodies.momentum()
        return p

    def angular_momentum(self) -> float:
        st = self.state
        x, v, m = st.x[self.free_idx], st.v[self.free_idx], st.m[self.free_idx]
        L = float(np.sum(m * (x[:, 0] * v[:, 1] - x[:, 1] * v[:, 0])))
        if self.bodies is not None:
            L += self.bodies.angular_momentum()
        return L

    def kinetic_energy(self) -> float:
        st = self.state
        f = self.free_idx
        ke = 0.5 * float(np.sum(st.m[f] * np.einsum("ij,ij->i", st.v[f], st.v[f])))
        if self.bodies is not None:
            ke += self.bodies.kinetic_energy()
        return ke

    def total_energy(self) -> float:
        if self.needs_forces:
            self.compute_forces()
        return self.kinetic_energy() + self.potential_energy

    def com_velocity(self) -> np.ndarray:
        """Centre-of-mass velocity of all mobile particles (fluid and proppant), figure 4."""
        st = self.state
        f = self.free_idx
        M = st.m[f].sum()
        p = (st.m[f, None] * st.v[f]).sum(axis=0)
        if self.bodies is not None:
            M += self.bodies.mass.sum()
            p = p + self.bodies.momentum()
        return p / M

    def watch(self) -> None:
        """Cheap divergence checks; on failure restore the last good state and raise."""
        st = self.state
        msg, who, hint = None, (), ""
        bad = ~np.isfinite(st.x).all(axis=1) | ~np.isfinite(st.v).all(axis=1)
        if bad.any():
            msg, who, hint = "NaN or inf in positions or velocities", np.nonzero(bad)[0], "time step too large"
        else:
            sp2 = np.einsum("ij,ij->i", st.v, st.v)
            fast = sp2 > self.speed_limit ** 2
            if fast.any():
                msg = f"particle speed {np.sqrt(sp2.max()):.3g} beyond the limit {self.speed_limit:.3g}"
                who, hint = np.nonzero(fast)[0], "time step too large or particles overlapping at the start"
            elif not self.box.periodic_y:
                lo, hi = self.y_bounds or (self.box.y_lo, self.box.y_hi)
                out = st.mobile & ((st.x[:, 1] < lo) | (st.x[:, 1] > hi))
                if out.any():
                    msg, who = "particle passed through a wall", np.nonzero(out)[0]
                    hint = "time step too large or body force too strong"
        if msg is None and self.bodies is not None and self.bodies.n > 1:
            gap, i, j = self.bodies.min_gap(self.box)
            tol = np.inf if self.overlap_tolerance is None else self.overlap_tolerance
            if gap < -tol:
                msg, who = f"proppant bodies {i} and {j} overlap by {-gap:.3g}", ()
                hint = "overlap at start or time step too large"
        if msg is None:
            for fm in self.forces:
                m = fm.check(st)
                if m:
                    msg, hint = m, "time step too large"
                    break
        if msg is not None:
            step = self.step_count
            if self._last_good is not None:
                self.restore(self._last_good)
                hint = self._explain(hint)
            raise DivergenceError(step, msg, who, hint)
        self._last_good = self.snapshot()

    def snapshot(self) -> dict:
        b = self.bodies
        snap = {"x": self.state.x.copy(), "v": self.state.v.copy(), "step": self.step_count, "time": self.time}
        if b is not None:
            snap.update(pos=b.pos.copy(), vel=b.vel.copy(), angle=b.angle.copy(), omega=b.omega.copy())
        return snap

    def restore(self, snap: dict) -> None:
        self.state.x[:] = snap["x"]
        self.state.v[:] = snap["v"]
        self.step_count, self.time = snap["step"], snap["time"]
        if self.bodies is not None:
            for k in ("pos", "vel", "angle", "omega"):
                getattr(self.bodies, k)[:] = snap[k]
        self.needs_forces = True
        self.nlist.pairs = None

    def __getstate__(self):
        d = self.__dict__.copy()
        d["_last_good"] = None
        return d
