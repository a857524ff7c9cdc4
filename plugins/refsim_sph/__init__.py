"""Built-in refsim plugin: the smoothed-particle-hydrodynamics method ``sph`` (section 3.2).

Density by summation (17) with the Lucy kernel (18), Tait/Monaghan pressure and viscous term
(19), core potential (20); walls of fixed particles; proppant as the core's rigid multisphere
disks coupled by the spline force (14); the equilibration of section 4, cached on disk.
"""
from refsim.hookspecs import hookimpl

from .force import SPHForce
from .method import SPHMethod

__all__ = ["SPHMethod", "SPHForce"]


@hookimpl
def refsim_register_methods():
    return [SPHMethod]


@hookimpl
def refsim_register_force_models():
    return [SPHForce]


@hookimpl
def refsim_register_presets():
    from .presets import PRESETS
    return [PRESETS]
