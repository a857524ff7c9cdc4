"""The Python API: :func:`make_scene`, :func:`plan`, :func:`run`, :func:`resume` and :func:`methods`
(re-exported by :mod:`refsim`).  The command line (:mod:`refsim.cli`) calls these, nothing else."""
from __future__ import annotations

import numbers
from contextlib import nullcontext

from . import runner
from .plan import plan_fields
from .registry import get_method
from .registry import make_scene  # noqa: F401  (a validated scene for an installed method)
from .registry import methods as _m
from .result import Result
from .scene import SceneError
from .storage import as_path, check_out_folder, folder_lock, writable_folder


def methods() -> dict:
    """Installed methods: ``{name: plugin_name}``."""
    return {k: v[1] for k, v in _m().items()}


def run(scene=None, *, out=None, progress=None, checkpoint_every=None, overwrite=False, plan=False,
        **fields) -> Result:
    """Run a channel scene and return its :class:`Result` (also saved to ``out`` if given).

    Parameters
    ----------
    scene : Scene, path to a TOML file, or None
        Fields may also be given as keywords (``method="pd", concentration=0.15, ...``).
    out : path, optional
        Folder for ``result.json``, ``arrays.npz`` and checkpoints.
    progress : callable, optional
        ``progress(run)`` called about once a second.
    checkpoint_every : int, optional
        Checkpoint every K steps (default: every 60 s when ``out`` is given).
    overwrite : bool
        Allow ``out`` to hold a result of a different scene.
    plan : bool
        Plan the run from ``rtol`` (:func:`refsim.plan.plan_run`): choose N (unless given), the
        time step and the averaging window (``max_time``) so that mu_eff reaches the relative
        standard error ``rtol`` at the least predicted cost; an rtol out of reach raises
        :class:`SceneError` before any work.  Ignored for runs of fixed ``steps`` or ``time``.
    """
    checkpoint_every, progress = _checkpoint_every(checkpoint_every), _progress(progress)
    if out is not None:
        out = as_path(out, "out")
    if plan:
        _, fields = _plan_fields(scene, fields)
    sc = make_scene(scene, **fields)
    if out is None:
        return runner.run_method(get_method(sc.method), sc, progress=progress, checkpoint_every=checkpoint_every)
    with folder_lock(writable_folder(out)):    # then the checks see no other run's files half-way
        check_out_folder(out, sc, overwrite)
        return runner.run_method(get_method(sc.method), sc, progress=progress, out=out, checkpoint_every=checkpoint_every)


def plan(scene=None, **fields):
    """``(plan, fields)``: plan the scene given as for :func:`run` from its ``rtol``
    (:func:`refsim.plan.plan_fields`) and return the :class:`refsim.plan.Plan` with the keyword fields
    that carry it out; ``(None, fields)`` for a run of fixed ``steps`` or ``time``.  ``run(plan=True)``
    and ``refsim run --rtol`` both plan through here."""
    return _plan_fields(scene, fields)


def _plan_fields(scene, fields):
    return plan_fields(scene, **fields)


def resume(out, *, progress=None, checkpoint_every=None) -> Result:
    """Continue a stopped run from its folder; the result equals an uninterrupted run's.  The folder is
    locked meanwhile (:func:`refsim.storage.folder_lock`): a second run or resume in it is refused."""
    checkpoint_every, progress = _checkpoint_every(checkpoint_every), _progress(progress)
    out = as_path(out, "resume")
    with folder_lock(out) if out.is_dir() else nullcontext():   # a missing folder: the runner says so
        return runner.resume(out, progress=progress, checkpoint_every=checkpoint_every)


def _progress(progress):
    """None or a callable ``progress(run)`` (a number would fail only once the run is under way)."""
    if progress is not None and not callable(progress):
        raise SceneError("progress", progress, "a callable progress(run), or None")
    return progress


def _checkpoint_every(k):
    """None, or a whole number of steps >= 1 (0 would silently switch checkpoints off)."""
    if k is None:
        return None
    if isinstance(k, bool) or not isinstance(k, numbers.Integral) or k < 1:
        raise SceneError("checkpoint_every", k, "a whole number of steps >= 1 (omit it for a checkpoint every 60 s)")
    return int(k)
