"""Core pieces registered as a plugin like any other: the leap-frog integrator and the spline force."""
from .forces import SplineForce
from .hookspecs import hookimpl
from .simulation import LeapFrog


@hookimpl
def refsim_register_force_models():
    return [SplineForce]


@hookimpl
def refsim_register_integrators():
    return [LeapFrog]
