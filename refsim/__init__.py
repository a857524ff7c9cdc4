"""refsim: a pure-NumPy reference implementation of particle dynamics (PD) and SPH for a
proppant suspension flowing in a narrow channel, with the analytic Poiseuille/Einstein models.

Quick use::

    import refsim
    res = refsim.run(method="sph", concentration=0.15, n_particles=2500, seed=1)
    print(res.v_av, res.v_av_stderr, res.mu_eff)
"""
from __future__ import annotations

from .version import __version__  # noqa: E402,F401

from .hookspecs import hookimpl  # noqa: E402
from .interfaces import ForceModel, Integrator, Method, RunInfo, Thermostat  # noqa: E402
from .result import Result  # noqa: E402
from .scene import Scene, SceneError, load_scene, validate  # noqa: E402
from .simulation import DivergenceError, LeapFrog, Simulation  # noqa: E402
from .api import make_scene, methods, resume, run  # noqa: E402
from .correlation import load_correlation  # noqa: E402

__all__ = ["run", "resume", "make_scene", "Scene", "SceneError", "Result", "Simulation", "LeapFrog",
           "ForceModel", "Integrator", "Thermostat", "Method", "RunInfo", "DivergenceError", "hookimpl",
           "load_scene", "load_correlation", "methods", "__version__"]
