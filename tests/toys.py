"""The toy method of the runner tests: a small spline-force channel assembled from core pieces only
(no plugin physics), so that the run loop, stopping rule and checkpoints are tested on their own."""
import numpy as np

from refsim import theory
from refsim.channel import build_channel, set_flow_profile
from refsim.forces import SplineForce
from refsim.interfaces import Method, RunInfo
from refsim.simulation import LeapFrog, Simulation
from refsim.state import FLUID, PROPPANT


class Toy(Method):
    """N = 400, c = 0.1, seed 3 flows at v_av ~ 0.05; subclasses change the method->runner info
    through :attr:`info_extra` (e.g. a shorter ``min_time``, or no slow-mode floor; a
    ``speed_limit`` there sets the simulation's) and leave out the fields in :attr:`drop`
    (a :class:`~refsim.interfaces.RunInfo` without them)."""
    name = "toy"
    info_extra: dict = {}
    drop: tuple = ()

    def build(self, scene, rng):
        n = scene.n_particles
        a = 0.3 * np.sqrt(4e4 / n)
        m, f = 0.09 * 4e4 / n, 0.3 * np.sqrt(4e4 / n)
        ch = build_channel(n_particles=n, concentration=scene.concentration, spacing=0.98 * a, member_spacing=a,
                           mass=m, rng=rng, proppant=scene.proppant)
        set_flow_profile(ch, 0.05)
        ch.state.v[ch.state.kind == FLUID] += rng.normal(scale=0.05, size=(ch.n_fluid, 2))
        forces = [SplineForce(a, f, 2.1 * a)]
        if ch.bodies is not None:
            forces.append(SplineForce(a, f, a, kinds=((PROPPANT, PROPPANT),)))
        tstar = theory.t_star(m, a, f)
        info = dict(channel_width=ch.w, f_p=ch.rho_f * 1e-3, density=ch.rho_s, concentration=ch.concentration,
                    n_proppant=ch.n_proppant, default_max_time=50.0, min_time=5.0, y_bounds=ch.y_bounds,
                    overlap_tolerance=0.5 * a, relaxation_time=None)
        info.update({k: v for k, v in self.info_extra.items() if k != "speed_limit"})
        for k in self.drop:
            info.pop(k)
        sim = Simulation(ch.state, ch.box, forces, LeapFrog(0.01 * tstar), bodies=ch.bodies,
                         body_force=1e-3, skin=0.3 * a, rng=rng, info=RunInfo(**info))
        sim.speed_limit = self.info_extra.get("speed_limit", 10.0)
        return sim
