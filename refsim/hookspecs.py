"""Hook specifications: the plugin author's reference.

A plugin is a module (or object) with functions decorated by ``refsim.hookimpl``
and advertised through the entry-point group ``refsim`` in its ``pyproject.toml``::

    [project.entry-points.refsim]
    mymethod = "my_package.plugin"

Every ``register_*`` hook returns a list of classes, each with a unique ``name``
(``refsim_register_presets``: of :class:`refsim.presets.MethodPresets`, each with a unique
``method``); two plugins registering the same name is an error.  The built-in methods ``pd``,
``sph`` and ``analytic`` are plugins of exactly this kind.
"""
# mypy: disable-error-code="empty-body"
# (a specification has no body: pluggy calls the plugins' implementations)
from __future__ import annotations

from typing import TYPE_CHECKING

import pluggy

if TYPE_CHECKING:
    from .interfaces import ForceModel, Integrator, Method, Thermostat
    from .presets import MethodPresets

hookspec = pluggy.HookspecMarker("refsim")
hookimpl = pluggy.HookimplMarker("refsim")


@hookspec
def refsim_register_methods() -> list[type[Method]]:
    """Return a list of :class:`refsim.interfaces.Method` subclasses.

    Each class has a class attribute ``name`` (what ``--method`` takes) and
    ``description`` (one line shown by ``refsim methods``), and implements
    ``build(scene, rng) -> Simulation`` or overrides ``run(scene, ...) -> Result``.
    """


@hookspec
def refsim_register_force_models() -> list[type[ForceModel]]:
    """Return a list of :class:`refsim.interfaces.ForceModel` subclasses.

    Each class must provide a classmethod ``example()`` returning an instance with
    typical parameters; the verification kit (:mod:`refsim.testing`) runs the
    antisymmetry, momentum and rotational-invariance checks on it.
    """


@hookspec
def refsim_register_integrators() -> list[type[Integrator]]:
    """Return a list of :class:`refsim.interfaces.Integrator` subclasses (constructed as ``cls(dt)``);
    the kit checks time reversibility and momentum conservation."""


@hookspec
def refsim_register_thermostats() -> list[type[Thermostat]]:
    """Return a list of :class:`refsim.interfaces.Thermostat` subclasses with a classmethod
    ``example(sim)`` returning an instance acting on ``sim``, a method ``target(sim)`` giving
    the thermal kinetic energy it aims at and ``measure(sim)`` giving the current one; the kit
    checks that it reaches its target."""


@hookspec
def refsim_register_presets() -> list[MethodPresets]:
    """Return a list of :class:`refsim.presets.MethodPresets`, one per method of the plugin: whether it
    is the default method of a scene, its parts of the presets of ``refsim reproduce``, its cases of
    ``refsim bench --work-precision`` and its compiled warm-up (:mod:`refsim.presets`).  The core
    assembles these verbs from every installed plugin's presets, so it names no method itself."""
