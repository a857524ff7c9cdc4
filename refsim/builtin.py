"""Core pieces registered as a plugin like any other: the leap-frog integrator, the spline force (14)
and the stripe thermostat (16)."""
from .forces import SplineForce
from .hookspecs import hookimpl
from .simulation import LeapFrog
from .thermostat import StripeBerendsen


@hookimpl
def refsim_register_force_models():
    return [SplineForce]


@hookimpl
def refsim_register_integrators():
    return [LeapFrog]


@hookimpl
def refsim_register_thermostats():
    return [StripeBerendsen]
