"""What a method's plugin brings to the core's verbs besides running a scene: the hook
``refsim_register_presets`` (:mod:`refsim.hookspecs`) returns one :class:`MethodPresets` per method.

The core names no method.  It assembles, from the installed plugins' presets in the order of their
``rank``:

* the method of a scene that names none (:attr:`refsim.Scene.method`, :func:`refsim.registry.default_method`);
* the methods, sizes and carriers of ``refsim reproduce`` (:data:`refsim.reproduce.PRESETS`) and the
  method of its power-law carrier study (:func:`refsim.reproduce.powerlaw`);
* the cases of ``refsim bench --work-precision`` (:func:`refsim.bench.tables`) and its c = 0 accuracy
  study (:func:`refsim.bench.c0_accuracy`);
* the compiled warm-up of ``refsim bench`` (:func:`refsim.registry.warm_up`).

A third method gets every verb by returning its own :class:`MethodPresets`; a method without one is
still run, swept and planned, but is in no preset.  The sizes named ``"quick"`` and ``"full"`` are
those of ``refsim reproduce --quick/--full`` and ``refsim bench --quick``/without it.
"""
from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from .scene import Scene


@dataclass(frozen=True)
class PresetPart:
    """A method's part of one preset of ``refsim reproduce`` (a key of :data:`refsim.reproduce.PRESETS`):
    the method is in that preset's ``methods``.

    Attributes
    ----------
    snapshot_steps : int
        ``quick``/``full``: steps of the snapshot of figures 2-3 after the build.
    rheology_carriers : sequence of dict
        ``quick``/``full``: the method's entries of ``rheology_carriers`` (without ``"method"``:
        ``{}`` is its Newtonian carrier; else ``carrier``, ``behavior_index`` and optionally
        ``force_factors``).
    resolution_particles : sequence of int
        ``resolution``: the N of the method's sweeps of the resolution study.
    resolution_check : dict, optional
        ``resolution``: extra points (``particles``, ``concentrations``, ``seeds``) off the fit.
    """

    snapshot_steps: int = 0
    rheology_carriers: Sequence[Mapping[str, Any]] = ({},)
    resolution_particles: Sequence[int] = ()
    resolution_check: Mapping[str, Any] | None = None


@dataclass(frozen=True)
class BenchCases:
    """A method's cases of ``refsim bench --work-precision`` (:func:`refsim.bench.work_precision`),
    per size (``"quick"``, ``"full"``).

    Attributes
    ----------
    stderr : {size: [(concentration, N, length in relaxation times)]}
        Standard-error curves (:func:`refsim.bench.stderr_curve`).
    seed_scatter : {size: [(concentration, N, length in relaxation times, seeds)]}
        Seed-scatter checks (:func:`refsim.bench.seed_scatter`).
    c0_accuracy : {size: [(N, dt_factor or None)]}
        Runs of the c = 0 accuracy study (:func:`refsim.bench.c0_accuracy`); needs ``viscosity``.
    viscosity : callable, optional
        ``viscosity(parameters) -> (mu, tau)``: the viscosity the method prescribes and the relaxation
        time of its fluid, from a run's ``Result.parameters`` (a method whose viscosity is an output,
        not a parameter, has none).
    """

    stderr: Mapping[str, Sequence[tuple[float, int, float]]] = field(default_factory=dict)
    seed_scatter: Mapping[str, Sequence[tuple[float, int, float, tuple[int, ...]]]] = field(default_factory=dict)
    c0_accuracy: Mapping[str, Sequence[tuple[int, float | None]]] = field(default_factory=dict)
    viscosity: Callable[[Mapping[str, Any]], tuple[float, Any]] | None = None


@dataclass(frozen=True)
class MethodPresets:
    """What one method offers the core's verbs (the module docstring says which verb reads what).

    Attributes
    ----------
    method : str
        The method's ``name`` (a method its plugins register).
    rank : int
        Its place in every assembled list: lower first, then by name (the built-ins: 0, 1, ...).
    default : bool
        The method of a scene that names none; at most one installed method may say so.
    reproduce : {preset: PresetPart}
        Its parts of the presets of ``refsim reproduce`` (``"quick"``, ``"full"``, ``"resolution"``).
    power_law : callable, optional
        ``power_law(scene) -> (consistency, body_force)``: M of (8) and the default body force g0 of a
        power-law ``scene`` at c = 0; the method runs ``refsim reproduce powerlaw``.
    bench : BenchCases
        Its cases of ``refsim bench --work-precision``.
    warm_up : callable, optional
        ``warm_up()`` compiles (or loads from numba's cache) the compiled twins of its pair loops.
    """

    method: str
    rank: int = 100
    default: bool = False
    reproduce: Mapping[str, PresetPart] = field(default_factory=dict)
    power_law: Callable[[Scene], tuple[float, float]] | None = None
    bench: BenchCases = field(default_factory=BenchCases)
    warm_up: Callable[[], None] | None = None
