"""The ``dpd`` method: a channel scene of section 4 filled with a DPD fluid (c = 0 only).

Units: rc = 1, m = 1, kT = 1.  The fluid starts on the core's square lattice at spacing
a0 = 0.5 rc (density rho = 4 / rc^2); each wall is the core's two rows of fixed particles,
which take part in the DPD force (friction with a wall at rest gives no-slip).
"""
from __future__ import annotations

import math

import numpy as np

from refsim.channel import build_channel, set_flow_profile
from refsim.interfaces import Method, RunInfo
from refsim.scene import Scene, SceneError
from refsim.simulation import LeapFrog, Simulation
from refsim.state import FLUID

from .cost import COST_MODEL
from .force import DPDForce, StepClock

RC, MASS, KT, SPACING = 1.0, 1.0, 1.0, 0.5        # rc, m, kT, lattice spacing a0 (rho = 4)
A_FLUID, GAMMA = 25.0, 4.5                         # Groot-Warren fluid
A_WALL, GAMMA_WALL = 40.0, 40.0                    # fluid-wall: keep out, no slip
DT, DT_MAX = 0.02, 0.05                            # default step, largest accepted (GW: 0.04-0.06)
N_REF, G_REF = 400, 0.02                           # body force at N = 400 (w = 10 rc)


def viscosity_estimate(rho: float = MASS / SPACING ** 2, gamma: float = GAMMA, kT: float = KT, rc: float = RC,
                       m: float = MASS) -> float:
    """Mean-field 2D DPD shear viscosity, kinetic + dissipative (Groot-Warren/Marsh in 2D):
    ``mu = 6 m kT / (pi gamma rc^2) + pi gamma rho^2 rc^4 / 480`` (0.90 here; the profile curvature
    of long runs at N = 400, 900 gives 1.0 +- 0.05).
    Only used for the start profile and the relaxation time; the run measures mu_eff."""
    return 6 * m * kT / (math.pi * gamma * rc ** 2) + math.pi * gamma * rho ** 2 * rc ** 4 / 480


class DPDMethod(Method):
    """Groot-Warren dissipative particle dynamics in the channel (example plugin)."""

    name = "dpd"
    description = "example plugin: Groot-Warren DPD fluid, c = 0 only (tutorials/refsim-dpd)"
    label, color = "DPD", "tab:purple"                  # how tables and plots name it
    cost_model = COST_MODEL                             # what `refsim run --rtol` plans from (cost.py)

    def validate(self, scene: Scene) -> None:
        # Method-specific limits: say what is wrong and what is allowed (refsim.SceneError).
        if scene.concentration > 0 or scene.proppant:
            raise SceneError("concentration", scene.concentration,
                             "0 for the dpd example method (it has no proppant model)")
        if scene.dt_factor is not None:
            raise SceneError("dt_factor", scene.dt_factor, "not used by dpd (no t*): give dt instead")
        if scene.dt is not None and scene.dt > DT_MAX:
            raise SceneError("dt", scene.dt, f"a time step at most {DT_MAX} (DPD at A = 25, gamma = 4.5)")

    def build(self, scene: Scene, rng: np.random.Generator) -> Simulation:
        self.validate(scene)
        dt = scene.dt or DT
        # 1. geometry from the core: lattice fluid, two fixed wall rows per side, no proppant
        ch = build_channel(n_particles=scene.n_particles, concentration=0.0, spacing=SPACING,
                           member_spacing=SPACING, mass=MASS, rng=rng)
        st, w = ch.state, ch.w
        # 2. body force: g ~ N^(-3/2) keeps Re = rho^2 g w^3 / (8 mu^2) fixed, as (28) does for PD
        g = G_REF * (N_REF / ch.n_side ** 2) ** 1.5 if scene.body_force is None else scene.body_force
        mu = viscosity_estimate()
        # 3. start: Maxwell velocities at kT (net momentum removed) plus the profile (9), n = 1
        fl = np.nonzero(st.kind == FLUID)[0]
        v = rng.normal(0.0, math.sqrt(KT / MASS), (len(fl), 2))
        st.v[fl] = v - v.mean(axis=0)
        v_max = 0.0 if scene.init == "rest" else ch.rho_f * g * w * w / (8 * mu)
        if v_max:
            set_flow_profile(ch, v_max)
        # 4. the one force model; its random numbers are seeded from the scene's rng only
        force = DPDForce(A=A_FLUID, gamma=GAMMA, kT=KT, dt=dt, rc=RC, A_wall=A_WALL, gamma_wall=GAMMA_WALL,
                         seed=int(rng.integers(2 ** 63)))
        tau = w * w * ch.rho_f / (math.pi ** 2 * mu)              # viscous relaxation w^2 / (pi^2 nu)
        info = RunInfo(
            channel_width=w,
            channel_width_definition="w = n a0: n fluid lattice rows, wall inner rows at -a0/2 and w + a0/2",
            f_p=ch.rho_f * g, density=ch.rho_s, concentration=0.0, n_proppant=0,
            default_max_time=6.0 * tau, min_time=(0.5 if v_max else 1.0) * tau,
            relaxation_time=tau,          # slowest mode: the error floor and shortest window of the runner
            # the divergence watch: 5 sound speeds of the 2D virial equation of state
            speed_limit=5.0 * math.sqrt(KT / MASS + 2 * math.pi / 24 * A_FLUID * ch.rho_f),
            sample_every=1, profile_every=5, y_bounds=ch.y_bounds,
            parameters=dict(rc=RC, m=MASS, kT=KT, a0=SPACING, rho=ch.rho_f, A=A_FLUID, A_wall=A_WALL,
                            gamma=GAMMA, gamma_wall=GAMMA_WALL, sigma=force.sigma, dt=dt, g=g, mu_estimate=mu,
                            relaxation_time=tau, v_max_start=v_max, noise_seed=force.seed),
        )
        # 5. no thermostat (DPD is one), no rigid bodies (c = 0): only what the scene needs
        sim = Simulation(st, ch.box, [force], LeapFrog(dt), body_force=g, skin=0.3 * RC, rng=rng, info=info)
        sim.compute_forces()          # forces at step 0 with step key 0 ...
        force.step = 1                # ... then one fresh key per later force evaluation
        sim.attach(StepClock(force), 1)
        return sim
