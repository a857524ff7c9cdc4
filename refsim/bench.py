"""``refsim bench``: throughput of the step and speed against error (work-precision).

Throughput cases run in a fresh process each (so ``peak_rss_mb`` is that case's own
peak resident memory), one core, float64, the whole step (pairs, forces, integration,
thermostat, observers off).  Numbers are measured, never estimated.
"""
from __future__ import annotations

import concurrent.futures as cf
import csv
import math
import multiprocessing as mp
import resource
import time
from pathlib import Path

import numpy as np

from . import api, registry, theory
from .plan import accuracy_study, is_accuracy_row

SIZES = (2500, 10000, 40000)
LARGE = (160000,)


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def throughput_case(method: str, n_particles: int, concentration: float, seconds: float = 5.0,
                    seed: int = 0, finder: str | None = None, kernel: str = "numpy") -> dict:
    """Build a scene and time whole steps for about ``seconds`` of wall time (after a warm-up), with the
    pair kernel ``kernel`` (:mod:`refsim.kernels`).  ``compile_seconds`` is the compiled kernel's
    first call apart (numba compiling its functions, or loading them from its on-disk cache: run in a
    fresh process, this is what a run pays once at its start); 0 for the NumPy kernel."""
    from refsim import kernels, registry
    from refsim.registry import get_method
    t_compile = time.perf_counter()
    used = kernels.resolve(kernel)
    if used == "compiled":
        registry.warm_up()
    t_compile = time.perf_counter() - t_compile if used == "compiled" else 0.0
    sc = api.make_scene(method=method, n_particles=n_particles, concentration=concentration, seed=seed,
                           steps=1)
    t_build = time.perf_counter()
    sim = get_method(sc.method).build(sc, np.random.default_rng(seed))
    t_build = time.perf_counter() - t_build
    if finder:
        sim.nlist.finder = finder
    kernels.apply(sim, used)
    sim.watch_every = 10                         # the divergence watch stays on (a blow-up must not be timed)
    sim.run(5)                                   # warm-up: first forces, first pair build
    b0, s0 = sim.nlist.n_builds, sim.step_count
    steps, t0 = 0, time.perf_counter()
    while True:
        sim.run(10)
        steps += 10
        el = time.perf_counter() - t0
        if el >= seconds:
            break
    builds = max(sim.nlist.n_builds - b0, 1)
    return {"method": method, "n_particles": int(sim.state.n), "concentration": float(concentration),
            "particle_steps_per_second": sim.state.n * steps / el,
            "pairs_per_particle": len(sim.nlist.pairs) / sim.state.n,
            "steps_per_rebuild": (sim.step_count - s0) / builds,
            "peak_rss_mb": _peak_rss_mb(), "steps": steps, "seconds": el, "build_seconds": t_build,
            "finder": sim.nlist.finder, **{k if k != "numba" else "numba_version": v
                                           for k, v in kernels.record(sim).items()},
            "compile_seconds": t_compile}


def _isolated(fn, *args, **kw):
    ctx = mp.get_context("spawn")
    with cf.ProcessPoolExecutor(max_workers=1, mp_context=ctx) as ex:
        return ex.submit(fn, *args, **kw).result()


def throughput(methods=None, sizes=SIZES, concentrations=(0.0, 0.15), seconds=5.0, progress=None,
               kernels=("numpy",)):
    """:func:`throughput_case` for every method (None: every installed particle method,
    :func:`refsim.registry.particle_methods`) x N x c x kernel, each in a fresh process.  A (method, N, c)
    the method refuses (its ``validate``) is left out; a method that can run none of the concentrations
    (a fluid-only plugin at c > 0) is measured at c = 0 instead."""
    from .scene import SceneError
    rows = []
    for m in (registry.particle_methods() if methods is None else methods):
        for n in sizes:
            cases = []
            for c in dict.fromkeys(list(concentrations) + [0.0]):
                try:
                    api.make_scene(method=m, n_particles=n, concentration=c, steps=1)
                except SceneError:
                    continue
                cases.append(c)
            cases = [c for c in cases if c in concentrations] or cases[:1]
            for c in cases:
                for k in kernels:
                    row = _isolated(throughput_case, m, n, c, seconds, kernel=k)
                    rows.append(row)
                    if progress:
                        progress(row)
    return rows


def _steady_numbers(run):
    """Steady-state estimate of ``run`` now: (mean v_av, blocking SE, slow-mode floor, start time, window)."""
    est, start = run.steady_estimate()
    t, _ = run.com.arrays()
    if est is None or not len(t):
        return None
    floor = run.slow_mode_floor(start)
    return float(est.mean), float(est.stderr), float(floor), float(t[start]), float(t[-1] - t[start])


def stderr_curve(method: str, concentration: float, n_particles: int, seed: int = 1,
                 length_tau: float = 4.0, checkpoints: int = 12) -> list[dict]:
    """One run of ``length_tau`` relaxation times; the steady-state estimate of v_av (hence of
    mu_eff, eq. (12)) evaluated at ``checkpoints`` geometrically spaced times from the method's
    ``min_time`` on.  Each row is what the run would report had it stopped there: the relative
    standard error (blocking, bounded below by the slow-mode floor, as the stopping rule uses it)
    against the CPU seconds spent so far (build included).
    """
    from refsim.registry import get_method
    from refsim.runner import start_run
    c0 = time.process_time()
    sc = api.make_scene(method=method, concentration=concentration, n_particles=n_particles, seed=seed,
                           until_steady=True)
    run = start_run(get_method(sc.method), sc)
    sim, info = run.sim, run.sim.info
    tau = float(info.tau)
    t_first = max(float(info.min_time), 0.25 * tau)
    t_end = max(length_tau * tau, 1.5 * t_first)
    targets = np.geomspace(t_first, t_end, checkpoints)
    build_cpu = time.process_time() - c0
    w, f_p = info.channel_width, info.f_p
    rows = []
    for tt in targets:
        n = int(math.ceil(tt / sim.dt)) - sim.step_count
        if n > 0:
            sim.run(n)
        got = _steady_numbers(run)
        if got is None:
            continue
        mean, blk, floor, t_from, window = got
        se = max(blk, floor)
        rows.append({"study": "stderr", "method": method, "concentration": float(info.concentration),
                     "n_particles": int(sc.n_particles), "n_total": int(sim.state.n), "seed": seed,
                     "dt": float(sim.dt), "tau": tau, "min_time": float(info.min_time),
                     "time": float(sim.time), "cpu_seconds": time.process_time() - c0, "build_cpu_seconds": build_cpu,
                     "steady_from_time": t_from, "window_time": window,
                     "mu_eff": float(theory.effective_viscosity(f_p, w, mean)), "mu_eff_stderr_rel": se / abs(mean),
                     "blocking_stderr_rel": blk / abs(mean), "floor_stderr_rel": floor / abs(mean)})
    return rows


def tables(quick: bool = True) -> dict:
    """The cases of :func:`work_precision` from the installed methods' :class:`refsim.presets.BenchCases`
    (size ``"quick"`` or ``"full"``), methods in rank order (:func:`refsim.registry.presets`):
    ``{"stderr": ((method, concentration, N, run length in relaxation times), ...),
    "seed_scatter": ((method, concentration, N, length in tau, seeds), ...),
    "c0_accuracy": ((method, N, dt_factor or None), ...)}``."""
    size = "quick" if quick else "full"
    methods = registry.presets()
    return {study: tuple((m, *case) for m, p in methods.items() for case in getattr(p.bench, study).get(size, ()))
            for study in ("stderr", "seed_scatter", "c0_accuracy")}


def c0_accuracy(method: str, n_particles: int, dt_factor=None, rtol: float = 0.01) -> dict:
    """A method that prescribes its viscosity (:attr:`refsim.presets.BenchCases.viscosity`) at c = 0 to
    steady state: error of mu_eff (12) against the prescribed viscosity and RMS error of the profile
    against the Poiseuille profile (9), with the CPU seconds spent (``study = <method>_c0_accuracy``)."""
    from .scene import SceneError
    offered = registry.presets().get(method)
    viscosity = offered.bench.viscosity if offered is not None else None
    if viscosity is None:
        raise SceneError("method", method, "a method that prescribes its viscosity (refsim.presets.BenchCases.viscosity)")
    t0 = time.process_time()
    r = api.run(method=method, concentration=0.0, n_particles=n_particles, seed=0, dt_factor=dt_factor,
                until_steady=True, rtol=rtol)
    cpu = time.process_time() - t0
    mu, tau = viscosity(r.parameters)
    y = np.asarray(r.profile["y"]) - 0.5 * r.channel_width
    v = np.asarray(r.profile["v"])
    exact = theory.poiseuille_profile(y, r.channel_width, r.f_p, mu, 1.0)
    return {"study": accuracy_study(method), "method": method, "concentration": 0.0, "n_particles": r.n_particles,
            "n_total": r.n_total, "seed": 0, "dt": r.dt, "dt_factor": dt_factor if dt_factor is not None else "auto",
            "tau": tau, "time": r.time, "cpu_seconds": cpu, "steady_from_time": r.steady_from_time,
            "window_time": r.time - r.steady_from_time, "mu_eff": r.mu_eff,
            "mu_eff_stderr_rel": r.mu_eff_stderr / r.mu_eff, "mu_rel_error": r.mu_eff / mu - 1.0,
            "profile_rms_error": float(np.sqrt(np.mean((v - exact) ** 2)) / exact.max())}


def seed_scatter(method, concentration, n_particles, length_tau, seeds) -> dict:
    """Seed-to-seed scatter of the final mu_eff of equal runs against the standard error each run
    reports (blocking with the slow-mode floor): a ratio near 1 means the reported error is honest."""
    finals = [stderr_curve(method, concentration, n_particles, seed=s, length_tau=length_tau, checkpoints=2)[-1]
              for s in seeds]
    mu = np.array([r["mu_eff"] for r in finals])
    se = np.array([r["mu_eff_stderr_rel"] for r in finals])
    scatter = float(np.std(mu, ddof=1) / np.mean(mu))
    return {"study": "seed_scatter", "method": method, "concentration": finals[0]["concentration"],
            "n_particles": n_particles, "n_total": finals[0]["n_total"], "seed": "+".join(map(str, seeds)),
            "dt": finals[0]["dt"], "tau": finals[0]["tau"], "time": finals[0]["time"],
            "cpu_seconds": float(np.mean([r["cpu_seconds"] for r in finals])),
            "window_time": float(np.mean([r["window_time"] for r in finals])), "mu_eff": float(np.mean(mu)),
            "mu_eff_stderr_rel": float(np.mean(se)), "seed_scatter_rel": scatter,
            "scatter_over_stderr": scatter / float(np.mean(se))}


def work_precision(quick: bool = True, out=None, progress=None) -> list[dict]:
    """Speed against error, over the cases of :func:`tables` (the built-ins: SPH's accuracy at c = 0,
    PD at c = 0 and PD and SPH at c = 0.15, PD's seed scatter).

    * ``study = <method>_c0_accuracy`` (:func:`c0_accuracy`): error of mu_eff (12) against the
      prescribed viscosity and RMS profile error against (9), against CPU seconds, over N and the
      time-step factor (runs to steady state).
    * ``study = stderr``: one run per (method, c, N) gives the whole curve of the relative standard
      error of mu_eff against CPU seconds (:func:`stderr_curve`); with the c = 0 run at the same N,
      also mu_rel = mu_eff(c) / mu_eff(0) and its relative standard error sqrt(r_c^2 + r_0^2).
    * ``study = seed_scatter``: the scatter of mu_eff over seeds against the reported error.

    Every number is measured (``time.process_time`` of this process).  Rows share one set of
    columns (empty where a column does not apply); see docs/work-precision.md.
    """
    rows = []

    def keep(r):
        rows.append(r)
        if progress:
            progress(r)
    cases = tables(quick)
    for m, n, fac in cases["c0_accuracy"]:
        keep(c0_accuracy(m, n, fac, rtol=0.01 if quick else 0.003))
    for m, c, n, length in cases["stderr"]:
        for r in stderr_curve(m, c, n, seed=1, length_tau=length):
            keep(r)
    for m, c, n, length, seeds in cases["seed_scatter"]:
        keep(seed_scatter(m, c, n, length, seeds))
    # mu_rel at c = 0.15 where a c = 0 run of the same method and N exists (its final estimate)
    ref = {}
    for r in rows:
        if r["concentration"] == 0.0 and (r.get("study") == "stderr" or is_accuracy_row(r)) and \
                r.get("dt_factor", "auto") == "auto":
            ref[(r["method"], r["n_particles"])] = r       # the last (longest) one wins
    for r in rows:
        z = ref.get((r["method"], r["n_particles"]))
        if r["study"] == "stderr" and r["concentration"] > 0 and z is not None:
            r["mu_rel"] = r["mu_eff"] / z["mu_eff"]
            r["mu_rel_stderr_rel"] = float(np.hypot(r["mu_eff_stderr_rel"], z["mu_eff_stderr_rel"]))
    if out is not None:
        _write_wp(rows, Path(out))
    return rows


WP_COLUMNS = ("study", "method", "concentration", "n_particles", "n_total", "seed", "dt", "dt_factor", "tau",
              "min_time", "time", "cpu_seconds", "build_cpu_seconds", "steady_from_time", "window_time",
              "mu_eff", "mu_eff_stderr_rel", "blocking_stderr_rel", "floor_stderr_rel", "mu_rel",
              "mu_rel_stderr_rel", "mu_rel_error", "profile_rms_error", "seed_scatter_rel", "scatter_over_stderr")


def _write_wp(rows, out: Path):
    from .storage import atomic_write_bytes
    import io
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(WP_COLUMNS), restval="")
    w.writeheader()
    for r in rows:
        w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})
    atomic_write_bytes(out / "work_precision.csv", buf.getvalue().encode())
    plot_work_precision(rows, out)


def read_work_precision(path) -> list[dict]:
    """Rows of a work_precision.csv with the numbers as floats (for :func:`plot_work_precision`)."""
    rows = []
    with open(path, newline="") as fh:
        for r in csv.DictReader(fh):
            d = {}
            for k, v in r.items():
                try:
                    d[k] = float(v) if k not in ("study", "method", "seed", "dt_factor") and v != "" else v
                except ValueError:
                    d[k] = v
            d["n_particles"] = int(d["n_particles"])
            rows.append(d)
    return rows


def plot_work_precision(rows, out: Path) -> None:
    """docs/images/work_precision.png from the rows of the study (or of its CSV)."""
    out = Path(out)
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, 4.6))
    curves = {}
    for r in rows:
        if r["study"] == "stderr":
            curves.setdefault((r["method"], r["concentration"], r["n_particles"]), []).append(r)
    styles = ["-", "--", ":", "-."]
    seen = {}
    for (m, c, n), cur in sorted(curves.items()):
        key = (m, c > 0)
        k = seen.setdefault(key, [])
        ls = styles[len(k) % len(styles)]
        k.append(n)
        x = [r["cpu_seconds"] for r in cur]
        y = [r["mu_eff_stderr_rel"] for r in cur]
        col = registry.color(m) if c > 0 else "k"
        # faint: windows shorter than one relaxation time, where the runner does not stop (they
        # cannot show the slow mode's variance); solid: the errors a run may report
        ax.loglog(x, y, ls, marker="o", ms=2, color=col, alpha=0.3)
        ok = [(a, b) for a, b, r in zip(x, y, cur) if float(r["window_time"]) >= float(r["tau"])]
        if ok:
            ax.loglog(*zip(*ok), ls, marker="o", ms=4, color=col, label=f"{registry.label(m)} c = {c:.2f}, N = {n}")
        ax.annotate(f"N={n}", (x[-1], y[-1]), fontsize=7, xytext=(3, 0), textcoords="offset points")
    for r in rows:
        if r["study"] == "seed_scatter":
            ax.loglog([r["cpu_seconds"]], [r["seed_scatter_rel"]], "*", ms=11, color="k")
            ax.annotate(f"seed scatter {registry.label(r['method'])} c={r['concentration']:.2f} N={r['n_particles']}",
                        (r["cpu_seconds"], r["seed_scatter_rel"]), fontsize=7, xytext=(4, 4),
                        textcoords="offset points")
    ax.set_xlabel("CPU seconds (one core)")
    ax.set_ylabel("relative standard error of mu_eff")
    ax.set_title("standard error of mu_eff against CPU time (one run per line; solid: window >= tau,\n"
                 "where the runner may stop; faint: shorter windows; * = scatter over seeds)", fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    acc = [r for r in rows if is_accuracy_row(r)]
    acc_methods = list(dict.fromkeys(r["method"] for r in acc))
    for m in acc_methods:
        for fac, mk in (("auto", "o"), (0.02, "s")):
            sel = sorted((r for r in acc if r["method"] == m and str(r["dt_factor"]) == str(fac)),
                         key=lambda r: r["cpu_seconds"])
            if not sel:
                continue
            x = [r["cpu_seconds"] for r in sel]
            lab = ("default dt" if fac == "auto" else f"dt = {fac} t*") + \
                (f", {registry.label(m)}" if len(acc_methods) > 1 else "")
            bx.loglog(x, [abs(r["mu_rel_error"]) + 1e-6 for r in sel], mk + "-", label=f"|mu_eff / mu - 1|, {lab}")
            bx.loglog(x, [r["profile_rms_error"] for r in sel], mk + "--", label=f"RMS profile error / v_max, {lab}")
            for r in sel:
                bx.annotate(f"N={r['n_particles']}", (r["cpu_seconds"], r["profile_rms_error"]), fontsize=7)
    bx.set_xlabel("CPU seconds (one core)")
    bx.set_ylabel("relative error")
    bx.set_title(f"{', '.join(registry.label(m) for m in acc_methods)}, c = 0: error against (9) and the "
                 "prescribed viscosity", fontsize=9)
    bx.grid(True, which="both", alpha=0.3)
    bx.legend(fontsize=7)
    fig.tight_layout()
    tmp = out / ".work_precision.png"
    fig.savefig(tmp, dpi=120)
    tmp.replace(out / "work_precision.png")
    plt.close(fig)
