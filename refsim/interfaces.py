"""Abstract interfaces every particle method is assembled from.

Rules for implementers (the property kit in :mod:`refsim.testing` checks them):

1. A :class:`ForceModel` *adds* to ``state.f``; it never zeroes it, never moves
   particles, and gives exactly zero force for pairs at ``r >= cutoff`` (pairs in the
   Verlet skin are passed to it).  It acts only between the kind pairs it declares.
2. Pair forces are antisymmetric: whatever it adds to ``i`` it subtracts from ``j``,
   so total momentum is conserved to round-off.
3. An :class:`Integrator` advances the whole :class:`~refsim.simulation.Simulation`
   by one step ``dt``; it calls ``sim.compute_forces()`` for new forces and
   ``sim.bodies`` for rigid bodies, and must not draw random numbers.
4. A :class:`Thermostat` changes only velocities, after the integrator's step,
   using ``sim.rng`` if it needs randomness.
5. A :class:`Method` turns a validated :class:`~refsim.scene.Scene` into a
   :class:`~refsim.simulation.Simulation` (``build``) holding only the pieces the scene
   needs, or overrides ``run`` to answer in closed form.
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from typing import ClassVar

import numpy as np


class ForceModel(ABC):
    """A pair (or pair-based, e.g. SPH) force acting between declared particle kinds.

    Attributes
    ----------
    name : str
        Short identifier (used in reports and the property kit).
    cutoff : float
        Interaction range; forces are exactly zero at and beyond it.
    kinds : tuple of (int, int)
        Unordered pairs of particle kinds (``refsim.state.FLUID`` ...) it acts between.
    """

    name: ClassVar[str] = "force"
    cutoff: float
    kinds: tuple

    @abstractmethod
    def add_forces(self, state, pairs, sel) -> float:
        """Add this model's forces to ``state.f`` and return its potential energy.

        Parameters
        ----------
        state : refsim.state.ParticleState
        pairs : refsim.pairs.Pairs
            Current pairs with up-to-date ``dr`` (= x_i - x_j, minimum image) and ``r``.
        sel : ndarray of int or slice
            Indices into ``pairs`` of the pairs whose kinds this model acts between.
        """

    def check(self, state) -> str | None:  # pragma: no cover - optional hook
        """Optional divergence check; return a message if the state is unphysical."""
        return None

    def local_rates(self, state, pairs, sel):
        """Optional: this model's share of each particle's local stiffness, for the time step.

        Returns ``(gamma, omega2)``, arrays of shape ``(n, 2)`` (or None for a share the
        model does not have): the damping rate ``-d a_i,d / d v_i,d`` and the stiffness
        ``-d a_i,d / d x_i,d`` of particle i along x and y, its partners held fixed (the
        diagonal of the linearised equations of motion).  :meth:`refsim.simulation.Simulation.stability`
        sums them over the models and compares ``2 gamma dt + omega^2 dt^2`` with the
        leap-frog bound 4.  Models that leave it out are taken as never stiff.
        """
        return None


class Integrator(ABC):
    """Advances a simulation by one time step ``dt``."""

    name: ClassVar[str] = "integrator"

    def __init__(self, dt: float):
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"time step dt must be a positive finite number, got {dt!r}")
        self.dt = float(dt)

    @abstractmethod
    def step(self, sim) -> None:
        """Advance ``sim`` from time t to t + dt (positions, velocities, bodies, forces)."""


class Thermostat(ABC):
    """Changes velocities after each integrator step to control temperature."""

    name: ClassVar[str] = "thermostat"
    #: False if :meth:`apply` changes only free particles (never rigid bodies or their members):
    #: the run loop then skips re-placing the members after it
    touches_bodies: ClassVar[bool] = True

    @abstractmethod
    def apply(self, sim) -> None:
        """Rescale/perturb velocities of ``sim.state`` in place."""


class Method(ABC):
    """What a plugin registers: a named way to answer a channel scene.

    Subclasses set ``name`` and ``description`` and implement :meth:`build`; the
    default :meth:`run` builds the simulation and runs it through the shared loop
    (:func:`refsim.runner.run_simulation`).  A closed-form method overrides :meth:`run`.
    """

    name: ClassVar[str]
    description: ClassVar[str] = ""
    #: carrier rheologies (:data:`refsim.scene.CARRIERS`) the method can simulate; a scene with
    #: another is refused by :func:`refsim.make_scene` before any work
    carriers: ClassVar[tuple] = ("newtonian",)

    def validate(self, scene) -> None:
        """Raise :class:`refsim.scene.SceneError` for a scene this method cannot run."""

    @abstractmethod
    def build(self, scene, rng: np.random.Generator):
        """Return a :class:`refsim.simulation.Simulation` for ``scene``."""

    def run(self, scene, *, progress=None, out=None, checkpoint_every=None):
        from .runner import run_simulation
        return run_simulation(self, scene, progress=progress, out=out, checkpoint_every=checkpoint_every)
