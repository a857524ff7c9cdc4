"""Running a scene: the shared loop, stopping rules, checkpoints and the :class:`Result`."""
from __future__ import annotations

import math
import time as _time
from pathlib import Path

import numpy as np

from . import analysis
from . import checkpoint as _ck
from .observers import COMVelocity, ProppantSpread, VelocityProfile
from .result import Result
from .storage import temp_files

#: the checkpoint of a stopped run in its folder (data only, :mod:`refsim.checkpoint`)
CHECKPOINT = "checkpoint.npz"
#: the pickled checkpoint of refsim before the data-only format: never read, refused by name
LEGACY_CHECKPOINT = "checkpoint.pkl"


def _version() -> str:
    from . import __version__
    return __version__


class Run:
    """A simulation with its observers and stopping rule; saved as a data-only checkpoint
    (:meth:`save_checkpoint`, :func:`load_checkpoint`).

    The stopping rule is one of: a fixed number of steps (``scene.steps`` or
    ``scene.time / dt``), or *until steady*: the run is checked every ``check_every``
    steps and stops once it has run at least ``min_time`` (the method's bound on the start-up
    transient), the centre-of-mass series after ``min_time`` (and, with proppant, the proppant
    spread) has a stationary part found by MSER (:func:`refsim.analysis.detect_steady`) that
    starts before MSER's search limit and spans at least one relaxation time, the two halves of that part agree (:meth:`halves_agree`), and
    the standard error of its mean (blocking, bounded below by :meth:`slow_mode_floor`) is
    below ``rtol * |mean|``; it stops anyway at ``max_time``.
    """

    def __init__(self, method, scene, sim):
        self.method_name = method.name
        self.scene = scene
        self.sim = sim
        info = sim.info
        dt = sim.dt
        self.com = COMVelocity()
        self.sample_every = max(1, int(info.get("sample_every", 1)))
        sim.attach(self.com, self.sample_every)
        self.spread = None
        if sim.bodies is not None and sim.bodies.n:
            self.spread = ProppantSpread(info["channel_width"])
            sim.attach(self.spread, self.sample_every)
        self.profile = VelocityProfile(info["channel_width"], scene.n_layers, block=20)
        sim.attach(self.profile, max(1, int(info.get("profile_every", 5))))
        if scene.profile_every:
            sim.attach(self.profile.snapshot, scene.profile_every)
        if scene.steps is not None:
            self.max_steps, self.adaptive = int(scene.steps), False
        elif scene.time is not None:
            self.max_steps, self.adaptive = int(math.ceil(scene.time / dt - 1e-9)), False
        else:
            max_time = scene.max_time or info["default_max_time"]
            self.max_steps, self.adaptive = int(math.ceil(max_time / dt)), True
        self.min_steps = int(math.ceil(info.get("min_time", 0.0) / dt)) if self.adaptive else 0
        self.check_every = max(50, self.max_steps // 200) if self.adaptive else self.max_steps
        self.wall_seconds = 0.0
        self.stopped_because = ""
        self.done = False

    # ---------------------------------------------------------------------------
    def steady_estimate(self):
        """``(Estimate of the mean COM velocity, start index)`` over the stationary part.

        The start is the later of the starts detected in the COM velocity and (with
        proppant) in the proppant spread: both momentum and structure must have relaxed.
        """
        t, v = self.com.arrays()
        first = self.transient_index()
        if len(v) - first < 8:
            return None, first
        rows = v[first:] if self.spread is None else np.vstack([v[first:], np.asarray(self.spread.v[first:len(v)])])
        start = first + analysis.detect_steady(rows)
        return analysis.block_average(v[start:]), start

    def transient_index(self) -> int:
        """First sample at or after the method's ``min_time`` (its bound on the start-up transient;
        adaptive runs only).  MSER searches for the steady start from there, so no part of the
        transient the method knows of enters the average, however flat it looks under the noise."""
        if not self.adaptive:
            return 0
        t, _ = self.com.arrays()
        return int(np.searchsorted(t, self.sim.info.get("min_time", 0.0) - 1e-9 * self.sim.dt))

    def slow_mode_floor(self, start: int) -> float:
        """A lower bound on the standard error of the mean COM velocity from the slowest
        hydrodynamic mode: a window of length T holds at most ``T / (2 tau)`` independent samples
        of a mode that relaxes in ``tau`` (the method's ``relaxation_time``).  Blocking cannot see
        correlations longer than the window; seed-to-seed scatter in PD is 3-4x the blocking
        error without this floor."""
        tau = self.sim.info.get("relaxation_time")
        t, v = self.com.arrays()
        if not tau or len(v) - start < 2:
            return 0.0
        window = float(t[-1] - t[start])
        n_eff = max(window / (2.0 * tau), 1.0)
        return float(np.std(v[start:], ddof=1) / np.sqrt(n_eff))

    def window_long_enough(self, start: int) -> bool:
        """The steady window spans at least one relaxation time ``tau`` of the slowest mode (the
        method's ``relaxation_time``): a shorter window cannot show that mode's variance, so
        neither blocking nor :meth:`slow_mode_floor` could bound the error honestly (measured:
        PD windows of ~0.3 tau reported 1.6 % where the seeds scattered by 7 %; the integrated
        autocorrelation time of the PD centre-of-mass velocity is 0.2-0.5 tau at N = 1600)."""
        tau = self.sim.info.get("relaxation_time")
        t, _ = self.com.arrays()
        return not tau or (len(t) > start and float(t[-1] - t[start]) >= tau)

    def halves_agree(self, start: int) -> bool:
        """Geweke-style stationarity check: the block-averaged means of the two halves of the
        steady window agree within two combined standard errors, or within half of ``rtol``
        (catches a slow drift that MSER alone accepts)."""
        v = np.asarray(self.com.v[start:])
        if len(v) < 64:
            return False
        h = len(v) // 2
        a, b = analysis.block_average(v[:h]), analysis.block_average(v[h:])
        # a drift below half the asked tolerance is accepted even when the noise is tiny (SPH)
        allowed = max(2.0 * np.hypot(a.stderr, b.stderr), 0.5 * self.scene.rtol * abs(a.mean + b.mean) / 2)
        return abs(a.mean - b.mean) <= allowed

    def advance(self, progress=None, checkpoint_dir=None, checkpoint_every=None, checkpoint_seconds=None):
        """Run until the stopping rule says so; calls ``progress(run)`` now and then."""
        sim = self.sim
        last_ckpt_step, last_ckpt_wall = sim.step_count, _time.monotonic()
        last_report = 0.0
        chunk = max(1, min(self.check_every, 200))
        while not self.done:
            n = min(chunk, self.max_steps - sim.step_count)
            if n <= 0:
                self.stopped_because = self.stopped_because or "reached the requested length"
                self.done = True
                break
            t0 = _time.perf_counter()
            sim.run(n)
            self.wall_seconds += _time.perf_counter() - t0
            if self.adaptive and sim.step_count >= self.min_steps and sim.step_count % self.check_every < chunk:
                est, start = self.steady_estimate()
                err = max(est.stderr, self.slow_mode_floor(start)) if est is not None else np.inf
                # a start at MSER's search limit (half the series after min_time) means "not steady yet"
                first = self.transient_index()
                if est is not None and start - first < 0.45 * (len(self.com.v) - first) and \
                        self.window_long_enough(start) and \
                        err <= self.scene.rtol * abs(est.mean) and self.halves_agree(start):
                    self.stopped_because = (f"steady state with relative standard error "
                                            f"{err / abs(est.mean):.3g} <= rtol {self.scene.rtol}")
                    self.done = True
            if sim.step_count >= self.max_steps and not self.done:
                self.stopped_because = ("reached the requested length" if not self.adaptive else
                                        "reached max_time before the asked accuracy")
                self.done = True
            if checkpoint_dir is not None:
                due = (checkpoint_every and sim.step_count - last_ckpt_step >= checkpoint_every) or \
                      (checkpoint_seconds and _time.monotonic() - last_ckpt_wall >= checkpoint_seconds)
                if due or self.done:
                    self.save_checkpoint(checkpoint_dir)
                    last_ckpt_step, last_ckpt_wall = sim.step_count, _time.monotonic()
            if progress is not None and (self.done or _time.monotonic() - last_report > 1.0):
                progress(self)
                last_report = _time.monotonic()
        return self

    def save_checkpoint(self, folder) -> None:
        """Write ``folder/checkpoint.npz`` atomically (:mod:`refsim.checkpoint`)."""
        _ck.save(Path(folder) / CHECKPOINT, self, self.scene, step=int(self.sim.step_count),
                 time=float(self.sim.time), done=bool(self.done))

    # ---------------------------------------------------------------------------
    def result(self) -> Result:
        sim, info, scene = self.sim, self.sim.info, self.scene
        t, v = self.com.arrays()
        est, start = self.steady_estimate()
        if est is None:
            mean, err = (float(v.mean()) if len(v) else float("nan")), float("nan")
        else:
            mean, err = float(est.mean), max(float(est.stderr), self.slow_mode_floor(start))
        t_from = float(t[min(start, len(t) - 1)]) if len(t) else 0.0
        w, f_p = info["channel_width"], info["f_p"]
        mu = f_p * w ** 2 / (12.0 * mean) if mean else float("nan")
        mu_err = abs(mu) * err / abs(mean) if mean else float("nan")
        y, vp, vp_err = self.profile.average(t_from)
        fit = analysis.fit_parabola(y - 0.5 * w, vp)
        v_layers = float(np.mean(vp))
        zeros = getattr(fit, "zeros", (np.nan, np.nan))
        width = float(abs(zeros[1] - zeros[0])) if np.all(np.isfinite(zeros)) else float("nan")
        n = sim.state.n
        return Result(
            method=self.method_name, concentration=float(info["concentration"]),
            n_particles=int(scene.n_particles), n_total=int(n), seed=int(scene.seed), steps=int(sim.step_count), dt=float(sim.dt),
            time=float(sim.time), channel_width=float(w),
            channel_width_definition=info.get("channel_width_definition", "w = n a0"),
            body_force=float(sim.gravity), density=float(info["density"]), f_p=float(f_p),
            v_av=mean, v_av_stderr=err, mu_eff=float(mu), mu_eff_stderr=float(mu_err),
            parabola_deviation=float(fit.deviation),
            profile={"y": y.tolist(), "v": vp.tolist(), "v_stderr": vp_err.tolist()},
            wall_seconds=float(self.wall_seconds),
            particle_steps_per_second=float(n * sim.step_count / self.wall_seconds) if self.wall_seconds else 0.0,
            refsim_version=_version(), steady_from_time=t_from, hydrodynamic_width=width,
            v_max=float(getattr(fit, "v_max", np.nan)), v_av_layers=v_layers, n_proppant=int(info.get("n_proppant", 0)),
            concentration_requested=float(scene.concentration), stopped_because=self.stopped_because,
            scene=scene.to_dict(), parameters=dict(info.get("parameters", {})),
            snapshots=list(self.profile.snapshots),
            series={"time": t, "com_velocity": v,
                    **({"proppant_spread": np.asarray(self.spread.v)} if self.spread is not None else {})},
        )


def start_run(method, scene) -> Run:
    rng = np.random.default_rng(scene.seed)
    sim = method.build(scene, rng)
    return Run(method, scene, sim)


def run_simulation(method, scene, *, progress=None, out=None, checkpoint_every=None,
                   checkpoint_seconds=None) -> Result:
    """Build ``scene`` with ``method``, run it to its stopping rule and return the :class:`Result`.

    With ``out`` a checkpoint is written there every ``checkpoint_every`` steps or
    ``checkpoint_seconds`` seconds (default 60 s) and removed once the result is saved.
    """
    run = start_run(method, scene)
    return finish(run, progress=progress, out=out, checkpoint_every=checkpoint_every,
                  checkpoint_seconds=checkpoint_seconds)


def finish(run: Run, *, progress=None, out=None, checkpoint_every=None, checkpoint_seconds=None) -> Result:
    if out is not None and checkpoint_every is None and checkpoint_seconds is None:
        checkpoint_seconds = 60.0
    run.advance(progress=progress, checkpoint_dir=out, checkpoint_every=checkpoint_every,
                checkpoint_seconds=checkpoint_seconds)
    res = run.result()
    if out is not None:
        res.save(out)
        ck = Path(out) / CHECKPOINT
        if ck.exists():
            ck.unlink()
        _remove_checkpoint_temps(out)
    return res


def _remove_checkpoint_temps(out) -> None:
    """Remove temporary checkpoint files a kill inside a checkpoint write left in ``out``."""
    for tmp in temp_files(Path(out) / CHECKPOINT):
        try:
            tmp.unlink()
        except OSError:
            pass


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
    from .scene import SceneError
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
    from .plugins import get_method
    method = get_method(ck.scene.method if method is None else method)
    if method.name != ck.scene.method:
        raise _ck.CheckpointError(ck_path, f"a checkpoint of method {ck.scene.method!r}, not {method.name!r}")
    fresh = start_run(method, ck.scene)
    shapes = _fixed_shapes(fresh)
    run = _ck.restore(ck, fresh)
    _check_restored(run, shapes, ck_path)
    return run


def _check_folder_scene(out: Path, ck) -> None:
    """A folder whose result.json is of another scene than its checkpoint mixes two runs: refused."""
    res = out / "result.json"
    if not res.exists():
        return
    try:
        from .storage import read_json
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
    return {k: (a.shape, a.dtype) for k, a in arrays.items()}


def _check_restored(run: Run, shapes: dict, path) -> None:
    """The particle and body arrays keep the shapes of the fresh build; pair indices are in range."""
    restored = _fixed_shapes(run)
    for k, s in shapes.items():
        if restored.get(k) != s:
            raise _ck.CheckpointError(path, f"{k} of shape {restored.get(k, ('?',))[0]} where the scene "
                                      f"builds {s[0]}")
    sim = run.sim
    pairs, n = sim.nlist.pairs, sim.state.n
    if pairs is not None and len(pairs) and max(int(pairs.i.max()), int(pairs.j.max())) >= n:
        raise _ck.CheckpointError(path, "neighbour pairs out of range")
    if not (isinstance(sim.step_count, int) and 0 <= sim.step_count):
        raise _ck.CheckpointError(path, f"step count {sim.step_count!r}")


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
