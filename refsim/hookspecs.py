"""Hook specifications: the plugin author's reference.

A plugin is a module (or object) with functions decorated by ``refsim.hookimpl``
and advertised through the entry-point group ``refsim`` in its ``pyproject.toml``::

    [project.entry-points.refsim]
    mymethod = "my_package.plugin"

Every ``register_*`` hook returns a list of classes, each with a unique ``name``;
two plugins registering the same name is an error.  The built-in methods ``pd``,
``sph`` and ``analytic`` are plugins of exactly this kind.
"""
from __future__ import annotations

import pluggy

hookspec = pluggy.HookspecMarker("refsim")
hookimpl = pluggy.HookimplMarker("refsim")


@hookspec
def refsim_register_methods() -> list:
    """Return a list of :class:`refsim.interfaces.Method` subclasses.

    Each class has a class attribute ``name`` (what ``--method`` takes) and
    ``description`` (one line shown by ``refsim methods``), and implements
    ``build(scene, rng) -> Simulation`` or overrides ``run(scene, ...) -> Result``.
    """


@hookspec
def refsim_register_force_models() -> list:
    """Return a list of :class:`refsim.interfaces.ForceModel` subclasses.

    Each class must provide a classmethod ``example()`` returning an instance with
    typical parameters; the verification kit (:mod:`refsim.testing`) runs the
    antisymmetry, momentum and rotational-invariance checks on it.
    """


@hookspec
def refsim_register_integrators() -> list:
    """Return a list of :class:`refsim.interfaces.Integrator` subclasses (constructed as ``cls(dt)``);
    the kit checks time reversibility and momentum conservation."""


@hookspec
def refsim_register_thermostats() -> list:
    """Return a list of :class:`refsim.interfaces.Thermostat` subclasses with a classmethod
    ``example(sim)`` returning an instance acting on ``sim``, a method ``target(sim)`` giving
    the thermal kinetic energy it aims at and ``measure(sim)`` giving the current one; the kit
    checks that it reaches its target."""
