"""Running a scene: the shared loop, stopping rules, checkpoints and the :class:`Result`."""
from __future__ import annotations

import math
import re
import time as _time
import warnings
from dataclasses import fields
from pathlib import Path

import numpy as np

from . import analysis, kernels, theory
from . import checkpoint as _ck
from .interfaces import InfoError, RunInfo, _number
from .observers import MAX_FRAMES_MB, COMVelocity, Frames, ProppantSpread, VelocityProfile
from .result import Result
from .scene import SceneError
from .storage import CHECKPOINT, LEGACY_CHECKPOINT, temp_files  # noqa: F401  (runner.CHECKPOINT)



#: the most steps a run may take (as ``Scene.steps``), also when they follow from a time and dt
MAX_STEPS = 10**9


def _step_count(field: str, t: float, dt: float, slack: float = 0.0) -> int:
    """``ceil(t / dt)``, refused (before the first step) beyond :data:`MAX_STEPS`: ``--dt 1e-300
    --time 1`` would otherwise start 1e300 steps, and ``--dt 1e-320`` overflow."""
    from .scene import SceneError
    n = t / dt - slack
    if not (math.isfinite(n) and n <= MAX_STEPS):
        raise SceneError(field, t, f"at most {MAX_STEPS:.0e} steps of dt = {dt:.4g}, i.e. {field} <= "
                         f"{MAX_STEPS * dt:.4g} (or a larger dt)")
    return int(math.ceil(n))


#: the most layer velocities the profile snapshots of one run may hold (snapshots x n_layers): under
#: 4 MB of result.json (each snapshot keeps y and v), where --profile-every 1 at 1000 layers wrote 77 MB
MAX_SNAPSHOT_VALUES = 100_000


def _check_snapshots(scene, max_steps: int) -> None:
    """Refuse (before the first step) ``profile_every`` that would keep more than
    :data:`MAX_SNAPSHOT_VALUES` layer velocities in snapshots over the run's ``max_steps`` (for a run
    until steady: its cap)."""
    from .scene import SceneError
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


def _version() -> str:
    from .version import __version__
    return __version__


# ------------------------------------------------------------------------- the method -> runner contract
class MethodContractError(RuntimeError):
    """A method's ``build`` returned a :class:`~refsim.simulation.Simulation` that breaks the contract
    the runner relies on (:class:`refsim.interfaces.RunInfo`): a bug in the method, not in the scene.

    ``method`` names the method, ``key`` the :class:`RunInfo` field (or ``"speed_limit"``) at fault."""

    def __init__(self, method: str, key: str, problem: str, purpose: str):
        self.method, self.key = method, key
        super().__init__(f"method {method!r} broke the runner's contract: {problem}; the runner needs it "
                         f"for {purpose} (docs/plugins.md, section 3)")

    def __reduce__(self):  # picklable across process pools
        return (_contract_error, (self.method, self.key, str(self)))


def _contract_error(method, key, message):
    exc = MethodContractError.__new__(MethodContractError)
    exc.method, exc.key = method, key
    RuntimeError.__init__(exc, message)
    return exc


class MethodContractWarning(UserWarning):
    """A :class:`RunInfo` field the runner can do without, at a cost the warning names."""


#: The contract, by field of :class:`RunInfo`: ``key: (when required, what for, check)``.
INFO_CONTRACT = {f.name: (f.metadata["required"], f.metadata["purpose"], f.metadata["check"])
                 for f in fields(RunInfo)}


def build_checked(method, scene, rng):
    """``method.build(scene, rng)``, with a :class:`RunInfo` value out of its contract reported as
    :class:`MethodContractError` naming the method, then :func:`check_info`."""
    try:
        sim = method.build(scene, rng)
    except InfoError as exc:
        raise MethodContractError(getattr(method, "name", "?"), exc.key, f"RunInfo.{exc.key} = {exc.problem}", exc.purpose) from None
    except TypeError as exc:
        missing = re.search(r"RunInfo\.__init__\(\) missing .*?'(\w+)'", str(exc))
        if missing is None:
            raise
        key = missing.group(1)
        raise MethodContractError(getattr(method, "name", "?"), key, f"RunInfo lacks {key!r}", INFO_CONTRACT[key][1]) from None
    check_info(sim, getattr(method, "name", type(method).__name__))
    return sim


def check_info(sim, method_name: str = "?") -> None:
    """Check what only the simulation can tell of its :class:`RunInfo` (the values were checked when
    it was made): that ``sim.info`` is one, ``overlap_tolerance`` where there are rigid bodies, a
    finite ``speed_limit``; warn (:class:`MethodContractWarning`) for a left-out ``relaxation_time``.
    Raises :class:`MethodContractError` naming the field and what it is for."""
    info = getattr(sim, "info", None)
    if not isinstance(info, RunInfo):
        raise MethodContractError(method_name, "info", f"sim.info is a {type(info).__name__}, not a "
                                  "refsim.RunInfo", "everything it reports")
    bodies = getattr(sim, "bodies", None)
    if bodies is not None and getattr(bodies, "n", 0) > 0 and info.overlap_tolerance is None:
        raise MethodContractError(method_name, "overlap_tolerance", "RunInfo lacks 'overlap_tolerance' (the "
                                  "simulation has rigid bodies)", INFO_CONTRACT["overlap_tolerance"][1])
    if not info.relaxation_time_given:
        warnings.warn(f"method {method_name!r}: RunInfo has no 'relaxation_time' "
                      f"({INFO_CONTRACT['relaxation_time'][1]}), so its error bars are blocking-only, 3-4x "
                      f"too small for a fluctuating particle fluid; set it, or set it to None for a method "
                      f"without a fluctuating slow mode (docs/plugins.md, section 3)", MethodContractWarning,
                      stacklevel=2)
    limit = getattr(sim, "speed_limit", None)
    if _number(0.0, lo_open=True)(limit):
        raise MethodContractError(method_name, "speed_limit", f"sim.speed_limit = {limit!r} is not a finite "
                                  "number > 0", "the divergence watch's check for particles faster than the "
                                  "method can follow (e.g. 5 sound speeds)")


class Run:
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
        if scene.steps is not None:
            self.max_steps, self.adaptive = int(scene.steps), False
        elif scene.time is not None:
            self.max_steps, self.adaptive = _step_count("time", scene.time, dt, 1e-9), False
        else:
            max_time = scene.max_time or info.default_max_time
            self.max_steps, self.adaptive = _step_count("max_time", max_time, dt), True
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
        """First sample at or after the end of the start-up transient, :meth:`transient_time`
        (adaptive runs only).  MSER searches for the steady start from there, so no part of the
        transient the method knows of enters the average, however flat it looks under the noise."""
        if not self.adaptive:
            return 0
        t, _ = self.com.arrays()
        return int(np.searchsorted(t, self.transient_time() - 1e-9 * self.sim.dt))

    @property
    def measured(self) -> bool:
        """The transient is measured (``scene.transient = "measured"``, an until-steady run, and the
        method gave a time scale: ``relaxation_time`` or ``min_time``)."""
        info = self.sim.info
        return self.adaptive and getattr(self.scene, "transient", "assumed") == "measured" and \
            bool(info.tau or info.min_time)

    @property
    def transient_floor(self) -> float:
        """The earliest a measured transient may end: a quarter of the slow mode's time (the faster
        modes of the start-up, 9x and more faster, are then gone), never beyond the method's bound."""
        info = self.sim.info
        if not self.measured:
            return float(info.min_time)
        return min(float(info.min_time), 0.25 * float(info.tau or info.min_time))

    def measure_transient(self):
        """The start-up decay fitted to the centre-of-mass series so far
        (:func:`refsim.analysis.relaxation_end`), or None before there are 16 samples to fit.

        The fit skips the first tenth of the slow mode's time (the faster modes of the start), searches
        decay times from 1/50 to 5 times the method's ``relaxation_time`` (or ``min_time``) and asks
        for :data:`refsim.scene.TRANSIENT_PER_RTOL` ``* rtol`` of ``v_av`` left; cached per series length."""
        from .scene import TRANSIENT_PER_RTOL
        t, v = self.com.arrays()
        if self._fit is not None and self._fit[0] == len(v):
            return self._fit[1]
        scale = float(self.sim.info.tau or self.sim.info.min_time)
        keep = t >= 0.1 * scale
        fit = None
        if int(keep.sum()) >= 16:
            fit = analysis.relaxation_end(t[keep], v[keep], (0.02 * scale, 5.0 * scale),
                                          TRANSIENT_PER_RTOL * self.scene.rtol, t0=float(t[0]))
        self._fit = (len(v), fit)
        return fit

    def transient_time(self) -> float:
        """Where the start-up transient ends: the method's ``min_time``, or for a measured transient
        the end of the fitted decay (at least :attr:`transient_floor`; the method's bound while the
        fit is not yet confident: too short a series, or no decay bounded in the searched range)."""
        min_time = float(self.sim.info.min_time)
        if not self.measured:
            return min_time
        fit = self.measure_transient()
        if fit is None or not fit.confident:
            return min_time
        return max(float(fit.end), self.transient_floor)

    def transient_record(self) -> dict:
        """What :attr:`Result.transient` reports: the rule, the end used, the method's bound and the fit."""
        if not self.adaptive:
            return {}
        rec = {"rule": "measured" if self.measured else "assumed", "end": self.transient_time(),
               "min_time": float(self.sim.info.min_time)}
        fit = self.measure_transient() if self.measured else None
        if fit is not None:
            rec.update(tau=fit.tau, tau_ci=list(fit.tau_ci), amplitude=fit.amplitude / fit.v_inf if fit.v_inf else
                       float("nan"), reading="confident" if fit.confident else fit.why)
        elif self.measured:
            rec["reading"] = "too few samples"
        return rec

    def slow_mode_floor(self, start: int) -> float:
        """A lower bound on the standard error of the mean COM velocity from the slowest
        hydrodynamic mode: a window of length T holds at most ``T / (2 tau)`` independent samples
        of a mode that relaxes in ``tau`` (the method's ``relaxation_time``).  Blocking cannot see
        correlations longer than the window; seed-to-seed scatter in PD is 3-4x the blocking
        error without this floor."""
        tau = self.sim.info.tau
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
        tau = self.sim.info.tau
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

    def check_steady(self) -> bool:
        """The steady-state test of an until-steady run (see the class docstring); sets :attr:`done`
        and :attr:`stopped_because` when it passes, and :attr:`status` either way."""
        est, start = self.steady_estimate()
        floor = self.slow_mode_floor(start) if est is not None else 0.0
        err = max(est.stderr, floor) if est is not None else np.inf
        t, v = self.com.arrays()
        rtol = self.scene.rtol
        status = {"time": float(self.sim.time), "rtol": rtol}
        if est is None:
            status["waiting"] = "samples after min_time"
            self.status = status
            return False
        mean = abs(float(est.mean))
        t0 = float(t[min(start, len(t) - 1)])
        status.update(window_from=t0, window=float(t[-1]) - t0,
                      rel_err=float(err / mean) if mean else np.inf,
                      blocking_rel=float(est.stderr / mean) if mean else np.inf,
                      std_rel=float(np.std(v[start:], ddof=1) / mean) if mean and len(v) - start > 1 else np.inf)
        # a start at MSER's search limit (half the series after min_time) means "not steady yet"
        first = self.transient_index()
        tau = self.sim.info.tau
        if not start - first < 0.45 * (len(self.com.v) - first):
            status["waiting"] = "a steady part (the series after min_time still drifts)"
        elif not self.window_long_enough(start):
            status["waiting"] = f"a window of one relaxation time ({status['window']:.4g} of {tau:.4g})"
        elif not err <= rtol * abs(est.mean):
            status["waiting"] = f"relative standard error <= rtol {rtol:g}"
        elif not self.halves_agree(start):
            status["waiting"] = "the two halves of the window to agree (a slow drift)"
        else:
            self.stopped_because = (f"steady state with relative standard error "
                                    f"{err / abs(est.mean):.3g} <= rtol {rtol}")
            self.done = True
        self.status = status
        return self.done

    def eta(self):
        """``(simulated time still to run, basis)``: a prediction, not a promise.

        Fixed length: the steps left.  Until steady: after a check, the variance law of the planner
        (:mod:`refsim.plan`), relative standard error ``~ A / sqrt(T)`` over a window T, with A from
        this run (blocking ``B / sqrt(T)``, slow-mode floor ``s sqrt(2 tau / T)``) and at least one
        relaxation time; before it, the planner's prediction for the scene (measured methods), or at
        least the rest of the transient.  Never beyond ``max_time``.
        """
        sim = self.sim
        left_cap = max(self.max_steps - sim.step_count, 0) * sim.dt
        if self.done:
            return 0.0, "done"
        if not self.adaptive:
            return left_cap, "fixed length"
        st = self.status or {}
        rtol = self.scene.rtol
        if "rel_err" in st and np.isfinite(st["rel_err"]) and st["window"] > 0:
            T = st["window"]
            tau = self.sim.info.tau or 0.0
            need = T * (st["blocking_rel"] / rtol) ** 2
            if tau and st["std_rel"] > rtol:
                need = max(need, 2.0 * tau * (st["std_rel"] / rtol) ** 2)
            need = max(need, tau)
            return min(max(need - T, 0.0), left_cap), "A/sqrt(T) from this run"
        transient_left = max(self.transient_time() - sim.time, 0.0)
        if "planned_total" not in st:
            st["planned_total"] = self._planned_total()
            self.status = st
        if st["planned_total"] is not None:
            return min(max(st["planned_total"] - sim.time, transient_left), left_cap), "planner's model"
        return min(transient_left, left_cap), "at least the transient"

    def _planned_total(self):
        """The planner's predicted run length for this scene, or None (a method it has no data for)."""
        try:
            from .plan import model_of, predict
            sc = self.scene
            model = model_of(self.method_name)
            if (0.15 if sc.concentration > 0 else 0.0) not in model.measured:
                return None
            return float(predict(self.method_name, sc.concentration, sc.rtol, sc.n_particles,
                                 dt=self.sim.dt, model=model)["total"])
        except Exception:  # noqa: BLE001 - an estimate only
            return None

    def progress_text(self) -> str:
        """One line on where the run is and what its stopping rule waits for, with an ETA."""
        sim = self.sim
        v = self.com.v[-1] if self.com.v else float("nan")
        rate = sim.state.n * sim.step_count / self.wall_seconds if self.wall_seconds else 0.0
        tail = f"v_com = {v:.5g}, {rate / 1e6:.2f} M particle-steps/s"
        if self.done:
            return (f"done at t = {sim.time:.4g} (step {sim.step_count}): {self.stopped_because}; {tail}, "
                    f"{self.wall_seconds:.1f} s")
        left, basis = self.eta()
        per_wall = sim.time / self.wall_seconds if self.wall_seconds and sim.time else 0.0
        eta = f"ETA {format_seconds(left / per_wall)} ({basis})" if per_wall else "ETA ?"
        if not self.adaptive:
            frac = sim.step_count / max(self.max_steps, 1)
            return (f"step {sim.step_count}/{self.max_steps} ({100 * frac:.1f} %), t = {sim.time:.4g}; "
                    f"{tail}; {eta}")
        cap = f"cap t = {self.max_steps * sim.dt:.4g}"
        end = self.transient_time()
        st = self.status or {}
        if sim.time < end - 1e-9 * sim.dt:
            how = "min_time"
            if self.measured:
                fit = self.measure_transient()
                how = (f"measured: decay time {fit.tau:.4g}" if fit is not None and fit.confident else
                       f"min_time until the decay is measured")
            head = f"t = {sim.time:.4g}: start-up transient, averaging from t = {end:.4g} ({how})"
        elif "rel_err" in st:
            head = (f"t = {sim.time:.4g}: relative standard error {st['rel_err']:.3g}, asked rtol "
                    f"{self.scene.rtol:g} (window from t = {st['window_from']:.4g})")
            if not st["waiting"].startswith("relative standard error"):
                head += f", waiting for {st['waiting']}"
        elif "waiting" in st:
            head = f"t = {sim.time:.4g}: waiting for {st['waiting']}"
        else:
            head = f"t = {sim.time:.4g}: transient over, first steady-state check due"
        return f"{head}; {tail}; {eta}, {cap}"

    def save_checkpoint(self, folder) -> None:
        """Write ``folder/checkpoint.npz`` atomically (:mod:`refsim.checkpoint`)."""
        _ck.save(Path(folder) / CHECKPOINT, self, self.scene, step=int(self.sim.step_count),
                 time=float(self.sim.time), done=bool(self.done))

    @property
    def stopping_rule(self) -> str:
        """``"steps"``, ``"time"`` or ``"until_steady"``: the rule the run follows (a scene without
        ``steps`` or ``time`` runs until steady, whether or not it says ``until_steady``)."""
        if self.adaptive:
            return "until_steady"
        return "steps" if self.scene.steps is not None else "time"

    def stopping_record(self) -> dict:
        """:attr:`Result.stopping`: the rule in force with every value resolved."""
        dt = float(self.sim.dt)
        rec = {"rule": self.stopping_rule, "max_steps": int(self.max_steps), "max_time": self.max_steps * dt}
        if self.adaptive:
            rec.update(rtol=float(self.scene.rtol), min_time=float(self.transient_floor),
                       check_every=int(self.check_every), transient=self.scene.transient)
        return rec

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
            refsim_version=_version(), steady_from_time=t_from, hydrodynamic_width=width,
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


def _kernel_fields(sim) -> dict:
    """``kernel``, ``numba_version`` and ``threads`` of the result (:func:`refsim.kernels.record`)."""
    k = kernels.record(sim)
    return {"kernel": k["kernel"], "numba_version": k["numba"] or "", "threads": int(k["threads"])}


def format_seconds(s: float) -> str:
    """``42 s``, ``3 min 5 s``, ``2 h 10 min``."""
    if not np.isfinite(s):
        return "?"
    s = max(float(s), 0.0)
    if s < 1:
        return "< 1 s"
    if s < 60:
        return f"{s:.0f} s"
    if s < 3600:
        return f"{int(s // 60)} min {int(s % 60)} s"
    return f"{int(s // 3600)} h {int(s % 3600 // 60)} min"


def start_run(method, scene) -> Run:
    """Build ``scene`` with ``method`` (its rng from the scene's seed) and check what ``build``
    returned against the runner's contract (:func:`check_info`) before any step."""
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
        import signal as _signal
        self.signum, self.step, self.folder = int(signum), int(step), folder
        name = _signal.Signals(self.signum).name
        import shlex
        where = (f"checkpoint written: continue with `refsim run --resume {shlex.quote(str(folder))}`" if folder is not None
                 else "no output folder, nothing kept")
        super().__init__(f"{name} at step {step}: {where}")


class _Signals:
    """SIGINT and SIGTERM set a flag that the run loop reads between chunks of steps (never in the
    middle of a step or a write); the previous handlers come back afterwards.  Only in the main
    thread (where Python delivers signals)."""

    def __enter__(self):
        import signal
        import threading
        self.caught, self.old = None, {}
        if threading.current_thread() is threading.main_thread():
            for s in (signal.SIGINT, signal.SIGTERM):
                self.old[s] = signal.signal(s, self._handle)
        return self

    def _handle(self, signum, frame):
        self.caught = signum

    def __exit__(self, *exc):
        import signal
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
    from .registry import get_method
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
