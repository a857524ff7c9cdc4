"""Planning a run from the accuracy asked: ``refsim run --rtol R`` (issue 9, "Speed against error").

Size: one model (the cost model, the variance law and its inversion for a given rtol); its
functions share the measured tables and their interpolation.

Each method declares its cost model (:class:`CostModel`, ``Method.cost_model``): measured numbers
(for the built-ins the standard-error curves of ``refsim bench --work-precision``,
docs/images/work_precision.csv) carried to other N by the scaling laws (21)-(28) of section 3.3:

* **Variance law.**  The relative standard error of the steady mean of v_av (hence of mu_eff,
  eq. (12)) over a window of length T falls as ``A / sqrt(T)``: the runner's error is the larger
  of the blocking error ``B / sqrt(T)`` and the slow-mode floor ``s sqrt(2 tau / max(T, 2 tau))``
  (s = std(v) / |mean|), both ``~ T^-1/2`` once T > 2 tau.  So the window that reaches ``rtol``
  is ``T = max((B / rtol)^2, 2 tau (s / rtol)^2)`` (the second only if s > rtol): ``~ 1/rtol^2``.
  ``B`` and ``s`` are measured per (method, c, N) from the end of one run's curve.
* **Across N** (21)-(28): the box side, density, sound speed and Re are fixed, so the time step
  goes as ``t* ~ N^-1/2`` (26) for both methods (SPH: the sound CFL limit 0.4 h_eff / v_s binds
  up to N ~ 2.2e4); the relaxation time ``tau = w^2 rho / (pi^2 mu)`` goes as ``N^1/2`` for PD, whose
  viscosity falls as (25), and is fixed for SPH, whose viscosity is a parameter.  ``A`` is
  interpolated log-log between measured N and extrapolated with the law of its noise: PD at c = 0
  is thermal noise of the centre of mass, ``std(v) ~ sqrt(kT / M)`` with ``kT ~ D = f a / 12 ~ 1/N``
  and M fixed, so ``A = (std/mean) sqrt(2 tau) ~ N^-1/4``; with disks the noise is the disks'
  arrangement (the same number of disks at every N), ``A ~ sqrt(tau)``: ``N^1/4`` (PD), ``N^0`` (SPH).
* **Cost** = build + steps x particles / (particle-steps per CPU second), the throughput
  measured at each N (constant per particle-step beyond the measured range: fixed neighbours per
  particle).

The run length is ``max(start, min_time) + max(T, tau)`` with ``start`` the measured start of the
steady part (MSER, scaled with tau): the runner averages only after the method's transient bound
``min_time`` and over at least one relaxation time.  The plan keeps the method's default time
step, the largest stable one: the correlation time is physical (fixed in time units), so the
error per CPU second is best at the largest step.  The run itself still stops by the runner's
rule once the asked error is reached; ``max_time`` (twice the planned length) is only the cap.
"""
from __future__ import annotations

import csv
import math
from dataclasses import asdict, dataclass

from . import theory
from .registry import make_scene
from .scene import SceneError

#: Default cap on the predicted CPU seconds of a plan (an rtol costing more is refused).
MAX_CPU_SECONDS = 4 * 3600.0
#: Largest N the planner considers (SPH's viscous step limit takes over near 5e4).
N_MAX = 40_000
#: Candidate N when the user does not fix it: square lattices (the methods build round(sqrt N)^2).
CANDIDATES = tuple(k * k for k in (30, 32, 36, 40, 45, 50, 60, 70, 80, 90, 100, 120, 140, 160, 180, 200))
#: Planned max_time over the predicted run length (a cap; the stopping rule ends the run).
MAX_TIME_FACTOR = 2.0
#: The concentration of the measured runs with disks (``refsim bench --work-precision``): their rows
#: stand for every c > 0 (:attr:`CostModel.measured` has the keys 0.0 and this).
WITH_DISKS = 0.15


def accuracy_study(method: str) -> str:
    """The ``study`` of a method's rows of the c = 0 accuracy study (:func:`refsim.bench.c0_accuracy`):
    ``<method>_c0_accuracy``."""
    return f"{method}_c0_accuracy"


def is_accuracy_row(row) -> bool:
    """Whether a row of ``refsim bench --work-precision`` is one of the c = 0 accuracy study."""
    return row["study"] == accuracy_study(row["method"])

@dataclass(frozen=True)
class CostModel:
    """What :func:`plan_run` plans a method from: its measured standard-error curves and how they
    carry to other N (the module docstring).  A method declares its own as ``Method.cost_model``.

    Attributes
    ----------
    measured : dict
        ``{0.0: {N: row}, 0.15: {N: row}}``: per N, from the end of one run's curve (seed 1) of
        ``refsim bench --work-precision`` (:func:`table_from_rows`): dt, tau, min_time, steady_start
        (MSER start), s = relative std of v_av, B = blocking relative SE x sqrt(window), n_total,
        rate (particle-steps per CPU second), build (CPU s).  The c = 0.15 rows stand for every c > 0.
    a_exponent : (float, float)
        Exponent of A(N) beyond the measured range, at c = 0 and with disks.
    tau_exponent : float
        Exponent of the relaxation time tau(N) (and of min_time and the steady start).
    dt_exponent : float
        Exponent of the default time step dt(N): -1/2 for a step in units of t* (26), 0 for a fixed one.
    slow_mode_at_c0 : bool
        False for a fluid without a fluctuating slow mode at c = 0 (its run needs no window of tau).
    source : str
        Where the numbers were measured.
    time_step : callable, optional
        ``time_step(n_particles, concentration) -> dt``: the method's default step where it is not
        a power of N (several stability limits, each its own power: SPH's viscous limit ~ 1/N takes
        over from the sound limit ~ N^-1/2); None: ``dt_exponent`` carries the measured step.
    start_scale : callable, optional
        ``start_scale(scene) -> float``: the method's wait before averaging for the scene's start
        over its wait from the paper's start (the measured runs'); it scales the measured steady
        start and ``min_time`` (e.g. a start from a measured ``start_mu_rel`` waits less).  None:
        the method waits the same from every start.
    """

    measured: dict
    a_exponent: tuple = (0.0, 0.0)
    tau_exponent: float = 0.0
    dt_exponent: float = -0.5
    slow_mode_at_c0: bool = True
    source: str = ""
    time_step: object = None
    start_scale: object = None


MEASURED_FROM = "docs/images/work_precision.csv (refsim bench --work-precision, 2-core machine, one core)"



@dataclass(frozen=True)
class Plan:
    """What :func:`plan_run` chose.

    Attributes
    ----------
    method, concentration, rtol : the scene asked for.
    n_particles : int
        Lattice sites N (kept if the user gave it).
    dt : float
        Time step the method will use (its default, or the user's).
    start_time : float
        Expected start of the steady part (the measured MSER start, scaled with tau).
    window : float
        Averaging window in time units: ``max((B / rtol)^2, 2 tau (s / rtol)^2)`` (the variance law).
    total_time, max_time : float
        Predicted run length and the cap given to the run (``MAX_TIME_FACTOR`` x total).
    steps : int
        Predicted steps, ``total_time / dt``.
    cpu_seconds : float
        Predicted CPU seconds (one core) of the run.
    stderr_coefficient : float
        A of the variance law at this N: relative SE x sqrt(window) once the window is longer
        than 2 tau, the larger of the blocking coefficient B and s sqrt(2 tau).
    reason : str
        Human-readable account of the choice.
    """

    method: str
    concentration: float
    rtol: float
    n_particles: int
    dt: float
    start_time: float
    window: float
    total_time: float
    max_time: float
    steps: int
    cpu_seconds: float
    stderr_coefficient: float
    n_given: bool
    reason: str
    closed_form: bool = False

    def as_dict(self) -> dict:
        return asdict(self)

    def scene_fields(self) -> dict:
        """Scene fields that carry the plan out (the method picks the same default dt itself)."""
        return {"n_particles": self.n_particles, "until_steady": True, "rtol": self.rtol,
                "max_time": self.max_time}


# --------------------------------------------------------------------------- measured table
def table_from_csv(path) -> dict:
    """``{(method, c): {N: row}}`` from a work_precision.csv (:func:`table_from_rows`); the
    ``measured`` of each built-in method's :class:`CostModel` is its part of the committed CSV."""
    with open(path, newline="") as fh:
        return table_from_rows(list(csv.DictReader(fh)))


def table_from_rows(rows) -> dict:
    """``{(method, c): {N: row}}`` (c = 0.0, or :data:`WITH_DISKS` for any c > 0) from the rows of
    ``refsim bench --work-precision`` (:func:`refsim.bench.stderr_curve`; strings or numbers): per
    (method, c, N) the end of the seed-1 curve, B and s the largest over its last third.  A row of the
    c = 0 accuracy study (:func:`is_accuracy_row`: a run that stops at its first check) counts with
    ``min_time`` = its time."""
    curves: dict = {}
    for r in rows:
        if is_accuracy_row(r) and str(r["dt_factor"]) == "auto":
            r = dict(r, min_time=r["time"], build_cpu_seconds="0")   # stops at its first check
        elif r["study"] != "stderr" or str(r["seed"]) != "1":
            continue
        key = (r["method"], 0.0 if float(r["concentration"]) == 0 else WITH_DISKS)
        curves.setdefault(key, {}).setdefault(int(r["n_particles"]), []).append(r)
    out: dict = {}
    for key, by_n in curves.items():
        for n, rows in by_n.items():
            rows.sort(key=lambda r: float(r["time"]))
            last = rows[-1]
            tail = rows[-max(2, len(rows) // 3):]
            tau = float(last["tau"])
            # floor = s sqrt(2 tau / max(T, 2 tau)) (Run.slow_mode_floor), s = std(v) / |mean|
            sd = max(float(r.get("floor_stderr_rel") or 0.0) *
                     math.sqrt(max(float(r["window_time"]) / (2 * tau), 1.0)) for r in tail)
            blk = max(float(r.get("blocking_stderr_rel") or r["mu_eff_stderr_rel"]) *
                      math.sqrt(float(r["window_time"])) for r in tail)
            dt = float(last["dt"])
            cpu_run = float(last["cpu_seconds"]) - float(last["build_cpu_seconds"])
            steps = float(last["time"]) / dt
            out.setdefault(key, {})[n] = {
                "dt": dt, "tau": float(last["tau"]), "min_time": float(last["min_time"]),
                "steady_start": float(last["steady_from_time"]), "s": round(sd, 5), "B": round(blk, 5),
                "n_total": int(last["n_total"]), "rate": round(int(last["n_total"]) * steps / cpu_run, -2),
                "build": round(float(last["build_cpu_seconds"]), 2),
                **({"bias": float(last["mu_rel_error"])} if last.get("mu_rel_error") else {})}
    return out


def model_of(method: str) -> CostModel:
    """The installed method's :class:`CostModel`; SceneError if it has none."""
    from .registry import get_method
    model = get_method(method).cost_model
    if model is None:
        from .registry import methods
        have = ", ".join(n for n, (cls, _) in sorted(methods().items()) if cls.cost_model is not None)
        raise SceneError("method", method, f"a method with a measured cost model to plan from ({have}); "
                         "see refsim.plan.CostModel")
    return model


def _loglog(table: dict, key: str, n: int, exponent: float) -> float:
    """``table[N][key]`` interpolated log-log in N, extrapolated with ``N^exponent``."""
    ns = sorted(table)
    if n <= ns[0] or n >= ns[-1] or len(ns) == 1:
        ref = ns[0] if n <= ns[0] else ns[-1]
        return table[ref][key] * (n / ref) ** exponent
    for lo, hi in zip(ns, ns[1:]):
        if lo <= n <= hi:
            s = math.log(table[hi][key] / table[lo][key]) / math.log(hi / lo)
            return table[lo][key] * (n / lo) ** s
    raise AssertionError  # pragma: no cover


def _nearest(table: dict, n: int) -> int:
    return min(table, key=lambda k: abs(math.log(k / n)))


def _valid(method: str, concentration: float, n: int) -> bool:
    try:
        make_scene(method=method, concentration=concentration, n_particles=n, until_steady=True)
    except SceneError:
        return False
    return True


def _lattice(n: int) -> int:
    return int(round(math.sqrt(n))) ** 2


def predict(method: str, concentration: float, rtol: float, n_particles: int, dt=None, dt_factor=None,
            model: CostModel | None = None, start_scale: float = 1.0) -> dict:
    """The cost model at one N: dt, tau, start, window, total time, steps and CPU seconds."""
    model = model_of(method) if model is None else model
    disks = concentration > 0
    data = model.measured[WITH_DISKS if disks else 0.0]
    n = _lattice(n_particles)
    ref = _nearest(data, n)
    d = data[ref]
    scale = n / ref
    if model.time_step is not None:
        dt_default = float(model.time_step(n, concentration))
    else:
        dt_default = d["dt"] * scale ** model.dt_exponent           # t* ~ N^-1/2, (26) with (21)-(22)
    if dt is None and dt_factor is not None:
        dt = dt_factor * theory.t_star_at(n)
    step = dt_default if dt is None else float(dt)
    tau = d["tau"] * scale ** model.tau_exponent
    min_time = d["min_time"] * scale ** model.tau_exponent * start_scale
    start = d["steady_start"] / d["tau"] * tau * start_scale      # MSER start of the steady part
    ea = model.a_exponent[disks]
    sd = _loglog({k: {"s": max(v["s"], 1e-9)} for k, v in data.items()}, "s", n, ea - model.tau_exponent / 2)
    B = _loglog({k: {"B": max(v["B"], 1e-9)} for k, v in data.items()}, "B", n, ea)
    rate = _loglog({k: {"r": v["rate"]} for k, v in data.items()}, "r", n, 0.0)
    build = _loglog({k: {"b": max(v["build"], 1e-3)} for k, v in data.items()}, "b", n, 1.5)
    # the runner's error is max(blocking B / sqrt(T), floor s sqrt(2 tau / max(T, 2 tau)))
    window = max((B / rtol) ** 2, 2.0 * tau * (sd / rtol) ** 2 if sd > rtol else 0.0)
    A = max(B, sd * math.sqrt(2.0 * tau))
    # the runner averages only after min_time and over at least one relaxation time (Run.window_long_enough);
    # a fluid without a fluctuating slow mode (SPH's) needs no such window at c = 0
    total = max(start, min_time) + max(window, tau if (disks or model.slow_mode_at_c0) else 0.0)
    n_total = d["n_total"] * scale
    steps = int(math.ceil(total / step))
    cpu = build + steps * n_total / rate
    return {"n": n, "ref": ref, "dt": step, "dt_default": dt_default, "tau": tau, "min_time": min_time,
            "start": start, "A": A, "s": sd, "B": B, "window": window, "total": total, "steps": steps, "cpu": cpu,
            "rate": rate, "build": build, "n_total": n_total}


def plan_run(method: str, concentration: float, rtol: float, n_particles: int | None = None, *,
             dt: float | None = None, dt_factor: float | None = None,
             max_cpu_seconds: float = MAX_CPU_SECONDS, model: CostModel | None = None,
             start_scale: float = 1.0) -> Plan:
    """Choose N (unless given), time step and averaging window so that mu_eff (12) reaches the
    relative standard error ``rtol`` at the least predicted CPU time.  ``start_scale``: the wait
    before averaging over the measured runs' (:attr:`CostModel.start_scale`).

    Raises :class:`SceneError` (field ``rtol``) before any work when no candidate reaches
    ``rtol`` within ``max_cpu_seconds``, naming the smallest reachable rtol.
    """
    from .registry import get_method
    if get_method(method).closed_form():
        n = 2500 if n_particles is None else int(n_particles)
        return Plan(method, float(concentration), float(rtol), n, float("nan"), 0.0, 0.0, 0.0, 0.0, 0, 0.0,
                    0.0, n_particles is not None, f"the {method} method is a closed form: no sampling error to "
                    "plan for", closed_form=True)
    if not (isinstance(rtol, (int, float)) and 1e-4 <= rtol <= 0.5):
        raise SceneError("rtol", rtol, "a number in [0.0001, 0.5]")
    model = model_of(method) if model is None else model
    data = model.measured.get(WITH_DISKS if concentration > 0 else 0.0)
    if not data:
        raise SceneError("concentration", concentration, f"a concentration {method}'s cost model has measured "
                         f"data for ({', '.join(f'c = {c:g}' for c in sorted(model.measured))})")
    if n_particles is not None:
        make_scene(method=method, concentration=concentration, n_particles=int(n_particles), dt=dt,
                   dt_factor=dt_factor, until_steady=True)        # a bad N or dt fails here, before any work
        cands = [int(n_particles)]
    else:
        lo = min(data)
        cands = [n for n in CANDIDATES if lo <= n <= N_MAX and _valid(method, concentration, n)]
    preds = [predict(method, concentration, rtol, n, dt, dt_factor, model, start_scale) for n in cands]
    best = min(preds, key=lambda p: p["cpu"])
    if best["cpu"] > max_cpu_seconds:
        # smallest reachable rtol: the window that fits the CPU cap at each candidate N
        reach = []
        for p in preds:
            t_max = (max_cpu_seconds - p["build"]) * p["rate"] / p["n_total"] * p["dt"] - p["start"]
            if t_max > 0:
                reach.append(max(p["B"] / math.sqrt(t_max), p["s"] * math.sqrt(2 * p["tau"] / max(t_max, 2 * p["tau"]))))
        floor = f"rtol >= {min(reach):.3g}" if reach else "a coarser rtol"
        where = f"N = {best['n']}" if n_particles is not None else f"the cheapest N = {best['n']}"
        raise SceneError("rtol", rtol, f"{floor}: {method} at c = {concentration:g} needs about "
                         f"{best['cpu'] / 3600:.3g} CPU hours at {where} (window {best['window']:.3g} time units), "
                         f"over the cap of {max_cpu_seconds / 3600:.3g} CPU hours")
    c_note = "" if concentration in (0.0, WITH_DISKS) else \
        f" (the noise at c = {concentration:g} is taken from the measured c = {WITH_DISKS:g} runs)"
    ext = "" if min(data) <= best["n"] <= max(data) else \
        f"; N = {best['n']} is outside the measured {min(data)}-{max(data)}, B and s extrapolated by the scaling laws"
    if n_particles is None and len(preds) > 1:
        others = sorted(preds, key=lambda p: p["cpu"])[1:3]
        alt = ", ".join(f"N = {p['n']}: {p['cpu']:.3g} s" for p in others)
        why_n = f"N = {best['n']} is the cheapest of {len(preds)} candidates ({alt})"
    else:
        why_n = f"N = {best['n']} as given"
    d_ref = data[best["ref"]]
    if "bias" in d_ref:
        ext += (f"; {method} at c = 0 is noise-free, its error is the bias, measured {d_ref['bias']:+.2g} against "
                f"the prescribed viscosity at N = {best['ref']}")
    dt_txt = "the method's default (largest stable) step" if dt is None and dt_factor is None else "the given step"
    reason = (f"{why_n}; dt = {best['dt']:.4g}, {dt_txt}; the relative standard error is the larger of "
              f"the blocking error {best['B']:.3g} / sqrt(window) and the slow-mode floor {best['s']:.3g} "
              f"sqrt(2 tau / window) (measured{c_note}), so rtol = {rtol:g} needs a window of "
              f"{best['window']:.4g} after the steady start at t = {best['start']:.4g} "
              f"(tau = {best['tau']:.4g}; no stop before min_time = {best['min_time']:.4g}): about {best['total']:.4g} time units, {best['steps']} steps, "
              f"{best['cpu']:.3g} CPU s at {best['rate'] / 1e6:.2f} M particle-steps/s{ext}")
    return Plan(method=method, concentration=float(concentration), rtol=float(rtol), n_particles=best["n"]
                if n_particles is None else int(n_particles), dt=float(best["dt"]), start_time=float(best["start"]),
                window=float(best["window"]), total_time=float(best["total"]),
                max_time=float(MAX_TIME_FACTOR * best["total"]), steps=int(best["steps"]),
                cpu_seconds=float(best["cpu"]), stderr_coefficient=float(best["A"]),
                n_given=n_particles is not None, reason=reason)


def plan_scene(scene, n_given: bool, max_cpu_seconds: float = MAX_CPU_SECONDS) -> Plan:
    """:func:`plan_run` for a validated :class:`~refsim.scene.Scene` (N kept if ``n_given``)."""
    if scene.steps is not None or scene.time is not None:
        raise SceneError("rtol", scene.rtol, "planning only for a run to steady state (no steps or time)")
    from .registry import get_method
    model = get_method(scene.method).cost_model
    scale = float(model.start_scale(scene)) if model is not None and model.start_scale is not None else 1.0
    return plan_run(scene.method, scene.concentration, scene.rtol,
                    scene.n_particles if n_given else None, dt=scene.dt, dt_factor=scene.dt_factor,
                    max_cpu_seconds=max_cpu_seconds, start_scale=scale)


def describe(plan: Plan) -> str:
    """One paragraph for the CLI: what was chosen and why."""
    if plan.closed_form:
        return f"plan: {plan.reason}"
    return (f"plan: chose N = {plan.n_particles}, dt = {plan.dt:.4g}, averaging window {plan.window:.4g} "
            f"(run about {plan.total_time:.4g}, at most max_time = {plan.max_time:.4g}; predicted "
            f"{plan.cpu_seconds:.3g} CPU s) for rtol = {plan.rtol:g}, because {plan.reason}")


def _n_in_scene_file(scene) -> bool:
    import tomllib
    try:
        with open(scene, "rb") as fh:
            data = tomllib.load(fh)
    except (OSError, tomllib.TOMLDecodeError, UnicodeDecodeError):
        return False
    if set(data) == {"scene"}:
        data = data["scene"]
    return "n_particles" in data


def plan_fields(scene=None, max_cpu_seconds: float = MAX_CPU_SECONDS, **fields):
    """``(plan, fields)`` for :func:`refsim.run`: plan the scene given as for ``refsim.run`` and
    return the keyword fields that carry the plan out (N, ``until_steady``, ``max_time`` unless
    given).  N counts as given when it is a keyword, a key of the scene file, or the scene is a
    :class:`~refsim.scene.Scene` object.  Returns ``(None, fields)`` for a run of fixed length.
    """
    from .scene import Scene
    sc = make_scene(scene, **dict(fields))
    if sc.steps is not None or sc.time is not None:
        return None, fields
    n_given = fields.get("n_particles") is not None or fields.get("particles") is not None or \
        isinstance(scene, Scene) or (scene is not None and _n_in_scene_file(scene))
    plan = plan_scene(sc, n_given, max_cpu_seconds=max_cpu_seconds)
    if plan.closed_form:
        return plan, fields
    new = dict(fields)
    new.pop("particles", None)
    new["n_particles"] = plan.n_particles
    new["until_steady"] = True
    if sc.max_time is None:
        new["max_time"] = plan.max_time
    return plan, new
