"""Built-in refsim plugin: the particle-dynamics method ``pd`` (section 3.1 of the paper).

The fluid is a set of particles interacting by the spline force (14), proppant disks are
rigid multisphere bodies (15), the heat of the shear flow is taken out by a Berendsen
thermostat in a stripe at the left of the box (16); parameters (30)-(31) are scaled to
the number of particles by (21)-(28) (:mod:`refsim_pd.params`).
"""
from refsim.hookspecs import hookimpl

from .method import PDMethod

__all__ = ["PDMethod"]


@hookimpl
def refsim_register_methods():
    return [PDMethod]


@hookimpl
def refsim_register_presets():
    from .presets import PRESETS
    return [PRESETS]
