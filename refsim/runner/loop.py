"""The run loop: a :class:`Run` is a simulation with its observers, advanced in chunks of steps to
its stopping rule (:mod:`refsim.runner.stopping`), checkpointed now and then, reporting as it goes
(:mod:`refsim.runner.report`), and turned into a :class:`~refsim.result.Result`."""
from __future__ import annotations

import math
import signal
import shlex
import threading
import time as _time
from pathlib import Path

import numpy as np

from .. import checkpoint as _ck
from .. import kernels, theory, analysis
from ..observers import MAX_FRAMES_MB, COMVelocity, Frames, ProppantSpread, VelocityProfile
from ..result import Result
from ..scene import SceneError
from ..storage import CHECKPOINT, temp_files
from ..version import __version__
from .contract import build_checked
from .report import Reporting
from .stopping import StoppingRule, run_length


#: the most layer velocities the profile snapshots of one run may hold (snapshots x n_layers): under
#: 4 MB of result.json (each snapshot keeps y and v), where --profile-every 1 at 1000 layers wrote 77 MB
MAX_SNAPSHOT_VALUES = 100_000


def _check_snapshots(scene, max_steps: int) -> None:
    """Refuse (before the first step) ``profile_every`` that would keep more than
    :data:`MAX_SNAPSHOT_VALUES` layer velocities in snapshots over the run's ``max_steps`` (for a run
    until steady: its cap)."""
    n = max_steps // scene.profile_every
    if n * scene.n_layers > MAX_SNAPSHOT_VALUES:
        k = int(math.ceil(max_steps * scene.n_layers / MAX_SNAPSHOT_VALUES))
        raise SceneError("profile_every", scene.profile_every, f"at most {MAX_SNAPSHOT_VALUES} layer velocities in "
                         f"the snapshots of a run (here {n} snapshots of {scene.n_layers} layers over up to "
                         f"{max_steps} steps): profile_every >= {k}, or fewer n_layers")


def _frame_recorder(scene, sim, max_steps: int) -> tuple[Frames, str]:
    """The :class:`refsim.observers.Frames` of a run and the line saying their size, or a
    :class:`SceneError` before the first step when they would take more than
    :data:`refsim.observers.MAX_FRAMES_MB`."""
    w, lx = sim.info.channel_width, sim.box.lx
    nb = sim.bodies.n if sim.bodies is not None else 0
    capacity = max_steps // scene.snapshots_every + 1
    mb = Frames.megabytes(capacity, nb, lx / w)
    if mb > MAX_FRAMES_MB:
        k = math.ceil(scene.snapshots_every * mb / MAX_FRAMES_MB)
        raise SceneError("snapshots_every", scene.snapshots_every,
                         f"frames of at most {MAX_FRAMES_MB:g} MB ({capacity} frames of this run would take "
                         f"{mb:.3g} MB): snapshots_every >= {k}")
    note = (f"frames for refsim animate: every {scene.snapshots_every} steps, up to {capacity} frames, "
            f"{mb:.3g} MB (cap {MAX_FRAMES_MB:g} MB)")
    return Frames(w, lx, capacity, nb), note


class Run(StoppingRule, Reporting):
    """A simulation with its observers and stopping rule; saved as a data-only checkpoint
    (:meth:`save_checkpoint`, :func:`load_checkpoint`).

    The stopping rule is one of: a fixed number of steps (``scene.steps`` or
    ``scene.time / dt``), or *until steady*: the run is checked every ``check_every``
    steps and stops once it has run past the end of its start-up transient (the method's bound
    ``min_time``, or with ``scene.transient = "measured"`` the end read off the run's own decay,
    :meth:`transient_time`), the centre-of-mass series after that (and, with proppant, the proppant
    spread) has a stationary part found by MSER (:func:`refsim.analysis.detect_steady`) that
    starts before MSER's search limit and spans at least one relaxation time, the two halves of that part agree (:meth:`halves_agree`), and
    the standard error of its mean (blocking, bounded below by :meth:`slow_mode_floor`) is
    below ``rtol * |mean|``; it stops anyway at ``max_time``.

    :attr:`status` holds what the last steady-state check found (what the rule still waits for,
    the relative standard error, the window); :meth:`progress_text` and :meth:`eta` report it.
    """

    #: not saved in a checkpoint (rebuilt by the next check after a resume)
    checkpoint_transient = ("status", "_fit")
    #: added after checkpoints of a Run were first written: an older checkpoint restores without it
    #: (the CPU time then counts from the resume)
    checkpoint_added = ("cpu_seconds",)
    #: derived from the scene by the fresh build: a checkpoint's value must equal it (issue 31)
    checkpoint_derived = ("method_name", "max_steps", "adaptive", "check_every", "sample_every", "min_steps")

    def __init__(self, method, scene, sim):
        self.method_name = method.name
        self.scene = scene
        self.sim = sim
        info = sim.info
        dt = sim.dt
        self.com = COMVelocity()
        self.sample_every = info.sample_every
        sim.attach(self.com, self.sample_every)
        self.spread = None
        if sim.bodies is not None and sim.bodies.n:
            self.spread = ProppantSpread(info.channel_width)
            sim.attach(self.spread, self.sample_every)
        self.profile = VelocityProfile(info.channel_width, scene.n_layers, block=20)
        sim.attach(self.profile, info.profile_every)
        if scene.profile_every:
            sim.attach(self.profile.snapshot, scene.profile_every)
        self.max_steps, self.adaptive = run_length(scene, info, dt)
        if scene.profile_every:
            _check_snapshots(scene, self.max_steps)
        #: lines the progress printer shows once at the start (the frame recorder's size and cap)
        self.notes: list[str] = []
        self.frames = None
        if scene.snapshots_every:
            self.frames, note = _frame_recorder(scene, sim, self.max_steps)
            sim.attach(self.frames, scene.snapshots_every)
            self.notes.append(note)
        self._fit = None
        self.min_steps = int(math.ceil(self.transient_floor / dt)) if self.adaptive else 0
        self.check_every = max(50, self.max_steps // 200) if self.adaptive else self.max_steps
        self.wall_seconds = 0.0
        self.cpu_seconds = 0.0
        self.stopped_because = ""
        self.done = False
        self.status = {}

    # ---------------------------------------------------------------------------

    def advance(self, progress=None, checkpoint_dir=None, checkpoint_every=None, checkpoint_seconds=None,
                interrupted=None):
        """Run until the stopping rule says so (or ``interrupted()`` returns a signal number, asked
        after every step: a chunk of a large N outlasts a sweep's grace period); calls
        ``progress(run)`` now and then.  The rule's checks, checkpoints and reports happen at the
        ends of chunks of at most 200 steps, at multiples of the chunk whatever step the run was
        stopped and resumed at, so a run interrupted mid-chunk continues to the same numbers."""
        sim = self.sim
        last_ckpt_step, last_ckpt_wall = sim.step_count, _time.monotonic()
        last_report = 0.0
        chunk = max(1, min(self.check_every, 200))
        stop = None if interrupted is None else (lambda: interrupted() is not None)
        while not self.done:
            if stop is not None and stop():
                break
            n = min(chunk - sim.step_count % chunk, self.max_steps - sim.step_count)
            if n <= 0:
                self.stopped_because = self.stopped_because or "reached the requested length"
                self.done = True
                break
            t0, c0 = _time.perf_counter(), _time.process_time()
            end = sim.step_count + n
            sim.run(n, stop=stop)
            self.wall_seconds += _time.perf_counter() - t0
            self.cpu_seconds += _time.process_time() - c0
            if sim.step_count < end and stop is not None and stop():
                break                       # interrupted mid-chunk: no check here (finish checkpoints)
            if self.adaptive and sim.step_count >= self.min_steps and sim.step_count % self.check_every < chunk:
                self.check_steady()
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
        w, f_p = info.channel_width, info.f_p
        mu = float(theory.effective_viscosity(f_p, w, mean)) if f_p > 0 and mean > 0 else float("nan")
        mu_err = abs(mu) * err / abs(mean) if mean else float("nan")
        y, vp, vp_err = self.profile.average(t_from)
        fit = analysis.fit_parabola(y - 0.5 * w, vp)
        v_layers = float(np.mean(vp))
        zeros = getattr(fit, "zeros", (np.nan, np.nan))
        width = float(abs(zeros[1] - zeros[0])) if np.all(np.isfinite(zeros)) else float("nan")
        n = sim.state.n
        disks = {}
        if sim.bodies is not None and sim.bodies.n:
            disks = {"proppant_xy": np.array(sim.bodies.pos, dtype=float),
                     "proppant_radius": np.array(sim.bodies.radius, dtype=float)}
        return Result(
            method=self.method_name, concentration=float(info.concentration),
            n_particles=int(scene.n_particles), n_total=int(n), seed=int(scene.seed), steps=int(sim.step_count), dt=float(sim.dt),
            time=float(sim.time), channel_width=float(w),
            channel_width_definition=info.channel_width_definition,
            body_force=float(sim.body_force), density=float(info.density), f_p=float(f_p),
            v_av=mean, v_av_stderr=err, mu_eff=float(mu), mu_eff_stderr=float(mu_err),
            parabola_deviation=float(fit.deviation),
            profile={"y": y.tolist(), "v": vp.tolist(), "v_stderr": vp_err.tolist()},
            wall_seconds=float(self.wall_seconds), cpu_seconds=float(self.cpu_seconds),
            particle_steps_per_second=float(n * sim.step_count / self.wall_seconds) if self.wall_seconds else 0.0,
            refsim_version=__version__, steady_from_time=t_from, hydrodynamic_width=width,
            v_max=float(getattr(fit, "v_max", np.nan)), v_av_layers=v_layers, n_proppant=int(info.n_proppant),
            concentration_requested=float(scene.concentration), stopped_because=self.stopped_because,
            stopping_rule=self.stopping_rule, transient=self.transient_record(), stopping=self.stopping_record(),
            scene=scene.to_dict(), parameters=dict(info.parameters), **_kernel_fields(sim),
            snapshots=list(self.profile.snapshots),
            frame_arrays=self.frames.arrays() if self.frames is not None else {},
            frames=({"file": "frames.npz", "count": int(self.frames.count), "every": int(scene.snapshots_every),
                     "grid": [self.frames.ny, self.frames.nx]} if self.frames is not None else {}),
            series={"time": t, "com_velocity": v,
                    **({"proppant_spread": np.asarray(self.spread.v)} if self.spread is not None else {}),
                    **disks},
        )


# checkpoints record a Run by its public name (refsim.runner.Run), as before the runner was a package
Run.__module__ = "refsim.runner"


def _kernel_fields(sim) -> dict:
    """``kernel``, ``numba_version`` and ``threads`` of the result (:func:`refsim.kernels.record`)."""
    k = kernels.record(sim)
    return {"kernel": k["kernel"], "numba_version": k["numba"] or "", "threads": int(k["threads"])}


def start_run(method, scene) -> Run:
    """Build ``scene`` with ``method`` (its rng from the scene's seed) and check what ``build``
    returned against the runner's contract (:func:`check_info`) before any step."""
    kernels.resolve(getattr(scene, "kernel", "auto"))   # "compiled" without numba: refused before the build
    rng = np.random.default_rng(scene.seed)
    sim = build_checked(method, scene, rng)
    kernels.apply(sim, getattr(scene, "kernel", "auto"))    # NumPy or compiled pair loops (not run state)
    return Run(method, scene, sim)


def run_method(method, scene, *, progress=None, out=None, checkpoint_every=None) -> Result:
    """Answer ``scene`` with ``method``: a closed form by its own ``run``, a particle method by
    :func:`run_simulation` (what ``refsim.run`` does once the scene is validated)."""
    if type(method).closed_form():
        return method.run(scene, progress=progress, out=out, checkpoint_every=checkpoint_every)
    return run_simulation(method, scene, progress=progress, out=out, checkpoint_every=checkpoint_every)


def run_simulation(method, scene, *, progress=None, out=None, checkpoint_every=None,
                   checkpoint_seconds=None) -> Result:
    """Build ``scene`` with ``method``, run it to its stopping rule and return the :class:`Result`.

    With ``out`` a checkpoint is written there every ``checkpoint_every`` steps or
    ``checkpoint_seconds`` seconds (default 60 s) and removed once the result is saved.
    """
    building = getattr(progress, "building", None)   # a progress printer may announce the build
    if building is not None:
        building(scene)
    run = start_run(method, scene)
    return finish(run, progress=progress, out=out, checkpoint_every=checkpoint_every,
                  checkpoint_seconds=checkpoint_seconds)


class RunInterrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM stopped a run at a step boundary; ``folder`` holds its checkpoint (or None
    when the run had no output folder)."""

    def __init__(self, signum: int, step: int, folder=None):
        self.signum, self.step, self.folder = int(signum), int(step), folder
        name = signal.Signals(self.signum).name
        where = (f"checkpoint written: continue with `refsim run --resume {shlex.quote(str(folder))}`" if folder is not None
                 else "no output folder, nothing kept")
        super().__init__(f"{name} at step {step}: {where}")


class _Signals:
    """SIGINT and SIGTERM set a flag that the run loop reads between chunks of steps (never in the
    middle of a step or a write); the previous handlers come back afterwards.  Only in the main
    thread (where Python delivers signals)."""

    def __enter__(self):
        self.caught, self.old = None, {}
        if threading.current_thread() is threading.main_thread():
            for s in (signal.SIGINT, signal.SIGTERM):
                self.old[s] = signal.signal(s, self._handle)
        return self

    def _handle(self, signum, frame):
        self.caught = signum

    def __exit__(self, *exc):
        for s, h in self.old.items():
            signal.signal(s, h)
        return False


def finish(run: Run, *, progress=None, out=None, checkpoint_every=None, checkpoint_seconds=None) -> Result:
    if out is not None and checkpoint_every is None and checkpoint_seconds is None:
        checkpoint_seconds = 60.0
    with _Signals() as sig:
        run.advance(progress=progress, checkpoint_dir=out, checkpoint_every=checkpoint_every,
                    checkpoint_seconds=checkpoint_seconds, interrupted=lambda: sig.caught)
        if sig.caught is not None and not run.done:
            if out is not None:
                run.save_checkpoint(out)
            raise RunInterrupted(sig.caught, run.sim.step_count, out)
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
