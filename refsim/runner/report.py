"""Reporting: what a run says of itself while it runs (:class:`Reporting`, a base class of
:class:`refsim.runner.Run`: one line on where it is, what its stopping rule waits for, and an ETA),
and :class:`Progress`, the one printer of every long job (a run, a sweep, the oracle's solves, a
benchmark): a rate and an ETA, one updating line on a terminal, a plain line now and then otherwise
(logs of unattended runs), nothing with ``quiet``."""
from __future__ import annotations

import shutil
import sys
import time

import numpy as np

from ..plan import model_of, predict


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


class Reporting:
    """The progress text and ETA of :class:`refsim.runner.Run` (reads its clock, status and rule)."""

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
                       "min_time until the decay is measured")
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


class Progress:
    """The printer of every long job: ``what`` done ``k`` of ``total`` (when known), at a rate, with an
    ETA from that rate (over the ``done - start`` done by this process: ``start`` were done before).  On a terminal :meth:`update` keeps one line up to date; elsewhere (a log of an
    unattended job) it prints a plain line at most every ``every`` seconds, and always the last one.
    :meth:`event` prints a line that must not be lost (a run of a sweep finished) with the same
    prefix; :meth:`note` a line once.  ``quiet``: nothing.  A stream that breaks (``2>&1 | head``)
    silences the printer; the job goes on."""

    def __init__(self, what: str, total: int | None = None, *, stream=None, quiet: bool = False,
                 every: float = 10.0, tty: bool | None = None, unit: str = "", start: int = 0):
        self.what, self.total, self.unit, self.start = what, total, unit, int(start)
        self.stream = sys.stderr if stream is None else stream
        self.quiet, self.every = bool(quiet), float(every)
        self.tty = (hasattr(self.stream, "isatty") and self.stream.isatty()) if tty is None else bool(tty)
        self._clock = time.monotonic
        self.t0: float | None = None                # the first call's clock: the rate counts from there
        self._last, self._open, self.broken = -1e18, False, False

    def _print(self, msg: str, *, keep: bool) -> None:
        if self.quiet or self.broken:
            return
        try:
            if self.tty and not keep:
                cols = max(shutil.get_terminal_size((120, 24)).columns - 1, 40)
                print("\r" + msg[:cols].ljust(cols), end="", file=self.stream, flush=True)
                self._open = True
            else:
                print(("\r" if self._open else "") + msg, file=self.stream, flush=True)
                self._open = False
        except (BrokenPipeError, ValueError):   # a closed pipe or stream: stop reporting, keep working
            self.broken = True

    def _now(self) -> float:
        now = self._clock()
        self.t0 = now if self.t0 is None else self.t0
        return now

    def head(self, done: int, now: float | None = None) -> str:
        """``what k/n (x %), rate, ETA``: the rate and ETA from the elapsed wall time."""
        now = self._now() if now is None else now
        elapsed = now - (self.t0 if self.t0 is not None else now)
        s = f"{self.what} {done}" + (f"/{self.total} ({100 * done / max(self.total, 1):.0f} %)" if self.total else "")
        if done > self.start and elapsed > 0:
            rate = (done - self.start) / elapsed
            s += f", {rate * 60:.3g}{' ' + self.unit if self.unit else ''}/min" if rate < 1 else \
                f", {rate:.3g}{' ' + self.unit if self.unit else ''}/s"
            if self.total:
                s += f", ETA {format_seconds((self.total - done) / rate)}"
        return s

    def _due(self, final: bool) -> float | None:
        """The clock if a throttled line is due now (always on a terminal and for the last line, else
        every ``every`` seconds), else None."""
        now = self._now()
        if not (self.tty or final or now - self._last >= self.every):
            return None
        self._last = now
        return now

    def update(self, done: int, text: str = "") -> None:
        """Progress now (throttled off a terminal; the last, ``done == total``, always shown)."""
        final = self.total is not None and done >= self.total
        now = self._due(final)
        if now is not None:
            self._print(self.head(done, now) + (f": {text}" if text else ""), keep=final)

    def line(self, text: str, *, final: bool = False) -> None:
        """A job's own progress line (a run's :meth:`Reporting.progress_text`), throttled as :meth:`update`."""
        if self._due(final) is not None:
            self._print(text, keep=final)

    def event(self, done: int, text: str) -> None:
        """A line kept in every log: ``[k/n] text`` with the rate and ETA."""
        self._print(f"[{self.head(done)}] {text}", keep=True)

    def note(self, text: str) -> None:
        """A line printed as it is."""
        self._print(text, keep=True)
