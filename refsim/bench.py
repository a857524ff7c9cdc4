"""``refsim bench``: throughput of the step and speed against error (work-precision).

Throughput cases run in a fresh process each (so ``peak_rss_mb`` is that case's own
peak resident memory), one core, float64, the whole step (pairs, forces, integration,
thermostat, observers off).  Numbers are measured, never estimated.
"""
from __future__ import annotations

import concurrent.futures as cf
import csv
import json
import multiprocessing as mp
import resource
import sys
import time
from pathlib import Path

import numpy as np

SIZES = (2500, 10000, 40000)
LARGE = (160000,)


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def throughput_case(method: str, n_particles: int, concentration: float, seconds: float = 5.0,
                    seed: int = 0, finder: str | None = None) -> dict:
    """Build a scene and time whole steps for about ``seconds`` of wall time (after a warm-up)."""
    import refsim
    from refsim.plugins import get_method
    sc = refsim.make_scene(method=method, n_particles=n_particles, concentration=concentration, seed=seed,
                           steps=1)
    t_build = time.perf_counter()
    sim = get_method(sc.method).build(sc, np.random.default_rng(seed))
    t_build = time.perf_counter() - t_build
    if finder:
        sim.nlist.finder = finder
    sim.watch_every = 10**9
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
            "finder": sim.nlist.finder}


def _isolated(fn, *args, **kw):
    ctx = mp.get_context("spawn")
    with cf.ProcessPoolExecutor(max_workers=1, mp_context=ctx) as ex:
        return ex.submit(fn, *args, **kw).result()


def throughput(methods=("pd", "sph"), sizes=SIZES, concentrations=(0.0, 0.15), seconds=5.0, progress=None):
    rows = []
    for m in methods:
        for n in sizes:
            for c in concentrations:
                row = _isolated(throughput_case, m, n, c, seconds)
                rows.append(row)
                if progress:
                    progress(row)
    return rows


def work_precision(quick: bool = True, out=None, progress=None) -> list[dict]:
    """Speed against error for the SPH channel at c = 0 (error of mu_eff against the prescribed
    viscosity and RMS profile error against (9)), over N and the time-step factor.

    Each row: method, n_particles, dt, cpu_seconds, mu_rel_error, profile_rms_error,
    mu_eff_stderr_rel.
    """
    import refsim
    from refsim import theory
    sizes = (900, 1600) if quick else (900, 2500, 10000, 40000)
    factors = (None,) if quick else (None, 0.02)
    rows = []
    for n in sizes:
        for fac in factors:
            t0 = time.process_time()
            r = refsim.run(method="sph", concentration=0.0, n_particles=n, seed=0, dt_factor=fac,
                           until_steady=True, rtol=0.01 if quick else 0.003)
            cpu = time.process_time() - t0
            nu = r.parameters.get("nu")
            rho = r.parameters.get("rho0", 1.0)
            y = np.asarray(r.profile["y"]) - 0.5 * r.channel_width
            v = np.asarray(r.profile["v"])
            exact = theory.poiseuille_profile(y, r.channel_width, r.f_p, nu * rho, 1.0)
            rows.append({"method": "sph", "n_particles": r.n_particles, "dt": r.dt,
                         "dt_factor": fac if fac is not None else "auto", "cpu_seconds": cpu,
                         "mu_rel_error": r.mu_eff / (nu * rho) - 1.0,
                         "mu_eff_stderr_rel": r.mu_eff_stderr / r.mu_eff,
                         "profile_rms_error": float(np.sqrt(np.mean((v - exact) ** 2)) / exact.max())})
            if progress:
                progress(rows[-1])
    if out is not None:
        _write_wp(rows, Path(out))
    return rows


def _write_wp(rows, out: Path):
    from .storage import atomic_write_bytes
    import io
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0]))
    w.writeheader()
    w.writerows(rows)
    atomic_write_bytes(out / "work_precision.csv", buf.getvalue().encode())
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(5, 4))
    cpu = [r["cpu_seconds"] for r in rows]
    ax.loglog(cpu, [abs(r["mu_rel_error"]) + 1e-6 for r in rows], "o-", label="|mu_eff / mu - 1|")
    ax.loglog(cpu, [r["profile_rms_error"] for r in rows], "s-", label="RMS profile error / v_max")
    for r in rows:
        ax.annotate(f"N={r['n_particles']}", (r["cpu_seconds"], r["profile_rms_error"]), fontsize=7)
    ax.set_xlabel("CPU seconds")
    ax.set_ylabel("relative error")
    ax.set_title("SPH, c = 0: speed against error")
    ax.legend(fontsize=8)
    fig.tight_layout()
    tmp = out / ".work_precision.png"
    fig.savefig(tmp, dpi=120)
    tmp.replace(out / "work_precision.png")
    plt.close(fig)


def add_parser(sub):
    p = sub.add_parser("bench", help="throughput and work-precision benchmarks",
                       description="Measure particle-steps/s, pairs per particle, steps per neighbour "
                                   "rebuild and peak memory per method and N; optionally speed against error.")
    p.add_argument("--quick", action="store_true", help="small sizes, short timing (under a minute)")
    p.add_argument("--large", action="store_true", help="also N = 1.6e5")
    p.add_argument("--methods", default="pd,sph", help="comma-separated methods (default pd,sph)")
    p.add_argument("--work-precision", action="store_true", dest="work_precision",
                   help="also run the work-precision study (writes PNG and CSV to --out)")
    p.add_argument("--out", default=None, help="folder for work_precision.png/csv")
    p.add_argument("--json", default=None, help="write {'runs': [...]} to this file")
    p.set_defaults(func=cmd_bench)


def cmd_bench(a) -> int:
    from .plugins import methods as installed
    from .scene import SceneError
    ms = [m for m in a.methods.split(",") if m]
    for m in ms:
        if m not in installed() or m == "analytic":
            raise SceneError("methods", m, "particle methods among " + ", ".join(sorted(set(installed()) - {"analytic"})))
    if a.work_precision and not a.out:
        raise SceneError("--out", None, "a folder for the work-precision PNG and CSV")
    sizes = (2500, 10000) if a.quick else SIZES + (LARGE if a.large else ())
    seconds = 2.0 if a.quick else 6.0
    concs = (0.15,) if a.quick else (0.0, 0.15)
    print(f"{'method':<7}{'N':>8}{'c':>6}{'Mps/s':>8}{'pairs/p':>9}{'steps/rebuild':>15}{'RSS MB':>9}")

    def show(r):
        print(f"{r['method']:<7}{r['n_particles']:>8}{r['concentration']:>6.2f}"
              f"{r['particle_steps_per_second'] / 1e6:>8.3f}{r['pairs_per_particle']:>9.1f}"
              f"{r['steps_per_rebuild']:>15.1f}{r['peak_rss_mb']:>9.0f}", flush=True)
    rows = throughput(ms, sizes, concs, seconds, progress=show)
    if a.json:
        from .storage import atomic_write_json
        keys = ("method", "n_particles", "concentration", "particle_steps_per_second", "pairs_per_particle",
                "steps_per_rebuild", "peak_rss_mb")
        atomic_write_json(a.json, {"runs": [{k: r[k] for k in keys} for r in rows],
                                   "machine": {"python": sys.version.split()[0], "numpy": np.__version__}})
    if a.work_precision:
        Path(a.out).mkdir(parents=True, exist_ok=True)
        wp = work_precision(quick=a.quick, out=a.out,
                            progress=lambda r: print(json.dumps(r), file=sys.stderr, flush=True))
        print(f"work-precision: {len(wp)} runs -> {Path(a.out) / 'work_precision.png'}")
    return 0
