"""Resuming a stopped run: read and verify its data-only checkpoint (:mod:`refsim.checkpoint`),
rebuild the run from its scene exactly as a fresh run is built, lay the saved state over it, check
that what the scene fixes (array shapes, observers, clock, series lengths) is the fresh build's, and
continue to the same numbers an uninterrupted run gives."""
from __future__ import annotations

import math
from pathlib import Path

from .. import checkpoint as _ck
from .. import kernels
from ..registry import get_method
from ..scene import SceneError
from ..storage import CHECKPOINT, LEGACY_CHECKPOINT, read_json
from ..result import Result
from .loop import Run, _remove_checkpoint_temps, finish, start_run


def load_checkpoint(out, method=None, scene=None) -> Run:
    """The :class:`Run` saved in ``out/checkpoint.npz``, ready to continue.

    The file is read and verified without running anything from it (:func:`refsim.checkpoint.read`);
    the run is then built from its scene exactly as a fresh run is (:func:`start_run`, with
    ``method``, default the installed method the scene names) and its dynamic state (particles,
    bodies, neighbour pairs, force-model state, clock, observers, random generator, ...) is
    overwritten from the checkpoint (:func:`refsim.checkpoint.restore`).  ``scene``: the scene the
    caller expects; a checkpoint of another scene is refused.  Raises
    :class:`refsim.checkpoint.CheckpointError` (a :class:`SceneError`) for a missing, damaged,
    foreign or mismatched checkpoint.
    """
    out = Path(out)
    ck_path = out / CHECKPOINT
    if not ck_path.exists():
        if (out / LEGACY_CHECKPOINT).exists():
            raise _ck.CheckpointError(out / LEGACY_CHECKPOINT, "a pickled checkpoint of an older refsim, "
                                      "which refsim no longer loads (a pickle can run any code); delete it "
                                      "and start the run again")
        raise SceneError("resume", str(out), f"a folder holding {CHECKPOINT} of a stopped run")
    ck = _ck.read(ck_path)
    if scene is not None and _ck.scene_hash(scene) != ck.scene_hash:
        raise _ck.CheckpointError(ck_path, "a checkpoint of another scene")
    _check_folder_scene(out, ck)
    method = get_method(ck.scene.method if method is None else method)
    if method.name != ck.scene.method:
        raise _ck.CheckpointError(ck_path, f"a checkpoint of method {ck.scene.method!r}, not {method.name!r}")
    fresh = start_run(method, ck.scene)
    shapes = _fixed_shapes(fresh)
    run = _ck.restore(ck, fresh)
    kernels.apply(run.sim, ck.scene.kernel)      # the kernel choice is checkpoint_transient
    _check_restored(run, shapes, ck_path)
    return run


def _check_folder_scene(out: Path, ck) -> None:
    """A folder whose result.json is of another scene than its checkpoint mixes two runs: refused."""
    res = out / "result.json"
    if not res.exists():
        return
    try:
        old = read_json(res).get("scene")
    except (OSError, ValueError, AttributeError):
        return
    if old is not None and _ck.scene_hash(old) != ck.scene_hash:
        raise _ck.CheckpointError(ck.path, "a checkpoint of another scene than the result.json beside it")


def _fixed_shapes(run: Run) -> dict:
    sim = run.sim
    arrays = {f"state.{k}": getattr(sim.state, k) for k in ("x", "v", "m", "kind", "fixed", "body", "f")}
    if sim.bodies is not None:
        arrays.update({f"bodies.{k}": getattr(sim.bodies, k) for k in
                       ("members", "owner", "offsets", "pos", "vel", "angle", "omega", "mass", "inertia", "radius")})
    out = {k: (a.shape, a.dtype) for k, a in arrays.items()}
    # what the scene fixes beyond the attributes refsim.checkpoint compares (checkpoint_derived): the
    # observers and their intervals, and the clock's offset from step_count * dt (0 for a fresh build)
    out["observer intervals"] = [(_observer_name(o), int(every)) for o, every in sim.observers]
    out["clock"] = float(sim.time) - sim.step_count * float(sim.dt)
    return out


def _observer_name(o) -> str:
    o = getattr(o, "__self__", o)
    return f"{type(o).__module__}.{type(o).__qualname__}"


def _check_restored(run: Run, shapes: dict, path) -> None:
    """The particle and body arrays keep the shapes of the fresh build; pair indices are in range; the
    observers and their intervals are the fresh build's; the step count is within the run's length and
    the clock is ``step_count * dt``; the series have one sample per ``sample_every`` steps."""
    restored = _fixed_shapes(run)
    sim = run.sim
    if not (type(sim.step_count) is int and 0 <= sim.step_count <= run.max_steps):
        raise _ck.CheckpointError(path, f"step count {sim.step_count!r}, not 0 .. {run.max_steps} (the run's "
                                  "length its scene builds)")
    for k in ("observer intervals", "clock"):
        want, got = shapes.pop(k), restored.pop(k)
        if k == "clock":
            ok = isinstance(got, float) and math.isfinite(got) and \
                abs(got - want) <= 1e-6 * max(1.0, abs(sim.step_count * float(sim.dt)))
            got = f"time {sim.time!r} at step {sim.step_count} (dt = {sim.dt!r})"
        else:
            ok = got == want
        if not ok:
            raise _ck.CheckpointError(path, f"{k}: {got} where the scene builds {want}")
    n_samples = sim.step_count // run.sample_every
    for name, series in (("com.t", run.com.t), ("com.v", run.com.v),
                         ("spread.v", run.spread.v if run.spread is not None else None)):
        if series is not None and len(series) != n_samples:
            raise _ck.CheckpointError(path, f"{name} has {len(series)} samples where {sim.step_count} steps "
                                      f"every {run.sample_every} give {n_samples}")
    for k, s in shapes.items():
        if restored.get(k) != s:
            raise _ck.CheckpointError(path, f"{k} of shape {restored.get(k, ('?',))[0]} where the scene "
                                      f"builds {s[0]}")
    pairs, n = sim.nlist.pairs, sim.state.n
    if pairs is not None and len(pairs) and max(int(pairs.i.max()), int(pairs.j.max())) >= n:
        raise _ck.CheckpointError(path, "neighbour pairs out of range")


def resume_run(run: Run, *, out=None, progress=None, checkpoint_every=None, checkpoint_seconds=None) -> Result:
    return finish(run, progress=progress, out=out, checkpoint_every=checkpoint_every,
                  checkpoint_seconds=checkpoint_seconds)


def resume(out, *, progress=None, checkpoint_every=None, checkpoint_seconds=None, method=None,
           scene=None) -> Result:
    """Continue a stopped run from ``out/checkpoint.npz``; the result equals an uninterrupted run's."""
    run = load_checkpoint(out, method=method, scene=scene)
    _remove_checkpoint_temps(out)
    return resume_run(run, out=out, progress=progress, checkpoint_every=checkpoint_every,
                      checkpoint_seconds=checkpoint_seconds)
