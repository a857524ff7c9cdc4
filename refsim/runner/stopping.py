"""The stopping rule of a run: how long it runs and when its answer is good enough.

A run stops after a fixed number of steps (``scene.steps`` or ``scene.time / dt``), or *until steady*:
past the start-up transient (the method's bound ``min_time``, or with ``scene.transient = "measured"``
the end read off the run's own decay), its centre-of-mass series (and, with proppant, the proppant
spread) has a stationary part found by MSER (:func:`refsim.analysis.detect_steady`) that spans at
least one relaxation time, whose two halves agree, and whose mean's standard error (blocking, bounded
below by the slow mode, :meth:`StoppingRule.slow_mode_floor`) is below ``rtol * |mean|``; it stops
anyway at ``max_time``.  :class:`StoppingRule` is the part of :class:`refsim.runner.Run` that decides
this; it reads the run's ``sim``, ``scene``, ``com``, ``spread``, ``adaptive`` and ``max_steps``."""
from __future__ import annotations

import math

import numpy as np

from .. import analysis
from ..scene import TRANSIENT_PER_RTOL, SceneError


#: the most steps a run may take (as ``Scene.steps``), also when they follow from a time and dt
MAX_STEPS = 10**9


def _step_count(field: str, t: float, dt: float, slack: float = 0.0) -> int:
    """``ceil(t / dt)``, refused (before the first step) beyond :data:`MAX_STEPS`: ``--dt 1e-300
    --time 1`` would otherwise start 1e300 steps, and ``--dt 1e-320`` overflow."""
    n = t / dt - slack
    if not (math.isfinite(n) and n <= MAX_STEPS):
        raise SceneError(field, t, f"at most {MAX_STEPS:.0e} steps of dt = {dt:.4g}, i.e. {field} <= "
                         f"{MAX_STEPS * dt:.4g} (or a larger dt)")
    return int(math.ceil(n))


def run_length(scene, info, dt) -> tuple[int, bool]:
    """``(max_steps, adaptive)`` of a run: its steps, its time in steps, or for a run until steady
    the steps of its ``max_time`` (the scene's, else the method's ``default_max_time``)."""
    if scene.steps is not None:
        return int(scene.steps), False
    if scene.time is not None:
        return _step_count("time", scene.time, dt, 1e-9), False
    return _step_count("max_time", scene.max_time or info.default_max_time, dt), True


class StoppingRule:
    """The stopping rule of :class:`refsim.runner.Run` (a base class of it: see the module's text).

    :attr:`status` holds what the last steady-state check found (what the rule still waits for, the
    relative standard error, the window)."""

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
