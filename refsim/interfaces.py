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
   needs, with a :class:`RunInfo` as its ``info`` (what the shared run loop must know), or
   overrides ``run`` to answer in closed form.
"""
from __future__ import annotations

import math
import numbers
import os
from abc import ABC, abstractmethod
from dataclasses import dataclass, field, fields
from typing import TYPE_CHECKING, Any, Callable, ClassVar

import numpy as np
import numpy.typing as npt

if TYPE_CHECKING:                          # types only: the foundations import nothing of refsim at run time
    from .pairs import Pairs
    from .plan import CostModel
    from .result import Result
    from .scene import Scene
    from .simulation import Simulation
    from .state import ParticleState

#: a value check of :class:`RunInfo`: None for a good value, else what the value must be
Check = Callable[[Any], "str | None"]
#: per-particle arrays, shape (n, 2)
Array = npt.NDArray[np.float64]


class InfoError(ValueError):
    """A :class:`RunInfo` value out of its contract: ``key`` the field, ``problem`` what it must be,
    ``purpose`` what the runner needs it for.  The runner reports it as a
    :class:`refsim.runner.MethodContractError` naming the method."""

    def __init__(self, key: str, problem: str, purpose: str):
        self.key, self.problem, self.purpose = key, problem, purpose
        super().__init__(f"RunInfo.{key}: {problem}")


def _number(lo: float | None = None, hi: float | None = None, lo_open: bool = False,
            integer: bool = False) -> Check:
    """A check: None for a finite (integer) number within the bounds, else what is wanted."""
    bounds = ([f"{'>' if lo_open else '>='} {lo:g}"] if lo is not None else []) + \
        ([f"<= {hi:g}"] if hi is not None else [])
    want = ("an integer" if integer else "a finite number") + (" " + " and ".join(bounds) if bounds else "")

    def check(v: Any) -> str | None:
        if isinstance(v, bool) or not isinstance(v, numbers.Integral if integer else numbers.Real):
            return want
        v = float(v)
        if not math.isfinite(v) or (lo is not None and (v <= lo if lo_open else v < lo)) or \
                (hi is not None and v > hi):
            return want
        return None
    return check


def _band(v: Any) -> str | None:
    try:
        lo, hi = (float(x) for x in v)
    except (TypeError, ValueError):
        return "a pair (lo, hi) of numbers"
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        return "a pair (lo, hi) of finite numbers with lo < hi"
    return None


def _optional(check: Check) -> Check:
    return lambda v: None if v is None else check(v)


class _NotGiven:
    """The default of :attr:`RunInfo.relaxation_time`: left out (warned about), not None (declared absent)."""

    def __repr__(self) -> str:
        return "NOT_GIVEN"

    def __reduce__(self) -> tuple[Callable[[], _NotGiven], tuple[()]]:
        return (_not_given, ())


def _not_given() -> _NotGiven:
    return NOT_GIVEN


NOT_GIVEN = _NotGiven()


def _item(required: str, purpose: str, check: Check, default: Any = None,
          factory: Callable[[], Any] | None = None) -> Any:
    """A :class:`RunInfo` field: ``required`` is ``"always"``, ``"with proppant"``, ``"particle
    methods"``, ``"recommended"`` or ``"optional"``; ``purpose`` is what the runner reads it for (the
    docs table and the errors)."""
    meta = {"required": required, "purpose": purpose, "check": check}
    if required == "always":
        return field(metadata=meta)
    if factory is not None:
        return field(default_factory=factory, metadata=meta)
    return field(default=default, metadata=meta)


@dataclass(frozen=True)
class RunInfo:
    """What a method's ``build`` tells the shared run loop (:mod:`refsim.runner`) about the
    :class:`~refsim.simulation.Simulation` it returns: the method -> runner contract.

    Required fields have no default; the values are checked once, here, when the object is made
    (:class:`InfoError` names the field, what it must be and what it is for).  The runner adds the
    checks that depend on the simulation (``overlap_tolerance`` with rigid bodies, a warning for a
    left-out ``relaxation_time``).  ``docs/plugins.md`` (section 3) shows :meth:`table` and a test
    keeps the two equal.  ``parameters`` (a dict) is the one part a method may still fill after
    ``build`` made the object (e.g. the iterations of an overlap relaxation).
    """

    #: a frozen dataclass: every field is derived from the scene and must equal the fresh build's on a
    #: resume (:mod:`refsim.checkpoint`), except ``parameters``, which may record the build's bookkeeping
    checkpoint_state: ClassVar[tuple[str, ...]] = ("parameters",)
    #: fields added after checkpoints were first written: an older checkpoint takes the fresh build's
    checkpoint_added: ClassVar[tuple[str, ...]] = ("speed_limit", "stability_every")

    channel_width: float = _item("always", "w, the width in mu_eff = f_p w^2 / (12 v_av) (12) and the range "
                                 "of the profile layers", _number(0.0, lo_open=True))
    f_p: float = _item("always", "the driving force per area f_p of (12) (rho_f g0: held fixed at every c, "
                       "the particles get g = g0 rho_f / rho_s)", _number(0.0))
    density: float = _item("always", "rho_s of (33), reported in result.json", _number(0.0, lo_open=True))
    concentration: float = _item("always", "the placed proppant fraction c, reported in result.json",
                                 _number(0.0, 1.0))
    n_proppant: int = _item("always", "the number of disks, reported in result.json", _number(0, integer=True))
    default_max_time: float = _item("always", "the cap on simulated time of an until-steady run without "
                                    "max_time", _number(0.0, lo_open=True))
    min_time: float = _item("always", "the bound on the start-up transient: an until-steady run averages and "
                            "tests for steady state only after it (about one viscous time w^2 / (pi^2 nu) "
                            "when disks must rearrange; less at c = 0 from the exact profile)", _number(0.0))
    y_bounds: tuple[float, float] = _item("always", "the band (lo, hi) mobile particles must stay in (Channel.y_bounds): "
                            "the divergence watch's check for particles through a wall", _band)
    overlap_tolerance: float | None = _item(
        "with proppant", "the overlap of two disks the divergence watch allows", _optional(_number(0.0)))
    relaxation_time: float | None | _NotGiven = _item(
        "recommended", "tau, the relaxation time of the slowest fluctuating mode (the viscous time "
        "w^2 / (pi^2 nu) of a particle fluid): the slow-mode floor std(v) / sqrt(T / 2 tau) of v_av_stderr "
        "and the shortest averaging window (one tau) of an until-steady run; without it the error bars "
        "are blocking-only, 3-4x too small for a fluctuating particle fluid (measured for PD); None "
        "declares a method without a fluctuating slow mode (SPH's laminar fluid at c = 0)",
        lambda v: None if v is None or v is NOT_GIVEN else _number(0.0, lo_open=True)(v), default=NOT_GIVEN)
    speed_limit: float | None = _item(
        "particle methods", "the divergence watch's speed limit (e.g. 5 sound speeds): a mobile particle "
        "faster than the method can follow stops the run as diverged (None: the simulation's "
        "speed_limit attribute, the contract before refsim 0.2)", _optional(_number(0.0, lo_open=True)))
    stability_every: int = _item("optional", "steps between the leap-frog stability checks of "
                                 "Simulation.stability (0: none)", _number(0, integer=True), 0)
    sample_every: int = _item("optional", "steps between centre-of-mass samples", _number(1, integer=True), 1)
    profile_every: int = _item("optional", "steps between profile samples", _number(1, integer=True), 5)
    channel_width_definition: str = _item("optional", "the convention of w in words (see refsim/channel.py)",
                                          lambda v: None if isinstance(v, str) else "a string", "w = n a0")
    parameters: dict[str, Any] = _item("optional", "every physical parameter used (a, m, f, a_cut, dt, t*, g, ...), "
                             "written to result.json", lambda v: None if isinstance(v, dict) else "a dict",
                             factory=dict)

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            problem = f.metadata["check"](v)
            if problem:
                raise InfoError(f.name, f"{v!r} is not {problem}", f.metadata["purpose"])
        if isinstance(self.y_bounds, list):
            object.__setattr__(self, "y_bounds", tuple(self.y_bounds))

    @property
    def relaxation_time_given(self) -> bool:
        """False if ``relaxation_time`` was left out (the runner warns), True if a number or None."""
        return not isinstance(self.relaxation_time, _NotGiven)

    @property
    def tau(self) -> float | None:
        """``relaxation_time`` as a number or None (left out counts as None)."""
        return None if isinstance(self.relaxation_time, _NotGiven) else self.relaxation_time

    @classmethod
    def table(cls) -> str:
        """The contract as the Markdown table of ``docs/plugins.md``, section 3."""
        words = {"always": "yes", "with proppant": "with rigid bodies", "particle methods": "yes (a particle method)",
                 "recommended": "recommended (a warning if missing)"}
        rows = ["| field | required | default | what the runner needs it for |", "| --- | --- | --- | --- |"]
        for f in fields(cls):
            req = f.metadata["required"]
            if req == "always":
                default = "–"
            elif f.default_factory is dict:
                default = "`{}`"
            else:
                default = f"`{f.default!r}`"
            rows.append(f"| `{f.name}` | {words.get(req, 'no')} | {default} | {f.metadata['purpose']} |")
        return "\n".join(rows)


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
    kinds: tuple[tuple[int, int], ...]

    @abstractmethod
    def add_forces(self, state: ParticleState, pairs: Pairs, sel: npt.NDArray[np.intp] | slice) -> float:
        """Add this model's forces to ``state.f`` and return its potential energy.

        Parameters
        ----------
        state : refsim.state.ParticleState
        pairs : refsim.pairs.Pairs
            Current pairs with up-to-date ``dr`` (= x_i - x_j, minimum image) and ``r``.
        sel : ndarray of int or slice
            Indices into ``pairs`` of the pairs whose kinds this model acts between.
        """

    def check(self, state: ParticleState) -> str | None:  # pragma: no cover - optional hook
        """Optional divergence check; return a message if the state is unphysical."""
        return None

    def local_rates(self, state: ParticleState, pairs: Pairs,
                    sel: npt.NDArray[np.intp] | slice) -> tuple[Array | None, Array | None] | None:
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
    #: the time step comes from the scene: a checkpoint may not change it (:mod:`refsim.checkpoint`)
    checkpoint_derived: ClassVar[tuple[str, ...]] = ("dt",)

    def __init__(self, dt: float) -> None:
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"time step dt must be a positive finite number, got {dt!r}")
        self.dt = float(dt)

    @abstractmethod
    def step(self, sim: Simulation) -> None:
        """Advance ``sim`` from time t to t + dt (positions, velocities, bodies, forces)."""


class Thermostat(ABC):
    """Changes velocities after each integrator step to control temperature."""

    name: ClassVar[str] = "thermostat"
    #: False if :meth:`apply` changes only free particles (never rigid bodies or their members):
    #: the run loop then skips re-placing the members after it
    touches_bodies: ClassVar[bool] = True

    @abstractmethod
    def apply(self, sim: Simulation) -> None:
        """Rescale/perturb velocities of ``sim.state`` in place."""


class Method(ABC):
    """What a plugin registers: a named way to answer a channel scene.

    Subclasses set ``name`` and ``description`` and implement :meth:`build`, whose simulation the
    shared loop runs (:func:`refsim.runner.run_method`).  A closed-form method overrides :meth:`run`
    instead.
    """

    name: ClassVar[str]
    description: ClassVar[str] = ""
    #: carrier rheologies (:data:`refsim.scene.CARRIERS`) the method can simulate; a scene with
    #: another is refused by :func:`refsim.make_scene` before any work
    carriers: ClassVar[tuple[str, ...]] = ("newtonian",)
    #: the method's name in tables, legends and titles (empty: ``name``)
    label: ClassVar[str] = ""
    #: its colour in plots, any matplotlib colour (None: one of the default cycle)
    color: ClassVar[str | None] = None
    #: what ``refsim run --rtol`` plans from (:class:`refsim.plan.CostModel`: the measured
    #: standard-error curves and their scaling with N); None: the method cannot be planned
    cost_model: ClassVar[CostModel | None] = None

    @classmethod
    def closed_form(cls) -> bool:
        """True for a method that answers in closed form (it overrides :meth:`run`): no particles to
        benchmark, no sampling error to plan for."""
        return cls.run is not Method.run

    def validate(self, scene: Scene) -> None:
        """Raise :class:`refsim.scene.SceneError` for a scene this method cannot run."""

    @abstractmethod
    def build(self, scene: Scene, rng: np.random.Generator) -> Simulation:
        """Return a :class:`refsim.simulation.Simulation` for ``scene`` whose ``info`` is a :class:`RunInfo`."""

    def run(self, scene: Scene, *, progress: Callable[..., Any] | None = None,
            out: str | os.PathLike[str] | None = None, checkpoint_every: int | None = None) -> Result:
        """A closed-form method overrides this and returns a :class:`refsim.Result` itself.  A particle
        method leaves it: :func:`refsim.runner.run_method` (what ``refsim.run`` calls) runs the
        simulation ``build`` returns through the shared loop."""
        raise NotImplementedError(f"{type(self).__name__} is a particle method: run it with refsim.run(...) "
                                  f"or refsim.runner.run_method(method, scene)")
