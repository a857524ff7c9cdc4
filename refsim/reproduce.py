"""``refsim reproduce``: the paper's figures 2-7 from sweeps, as PNG plus CSV.

Figures 4, 5 and 6 share one sweep (methods x concentrations x seeds at N particles) in
``DIR/sweep``; figure 7 adds the runs at 2N in ``DIR/sweep_2N``.  Everything goes through
:func:`refsim.sweep.sweep`, so an interrupted ``reproduce`` resumes where it stopped and a
second figure reuses the runs of the first.  The sizes live in :data:`PRESETS` only.
"""
from __future__ import annotations

import csv
import io
import sys
from pathlib import Path

import numpy as np

from . import plots
from . import sweep as _sweep
from .scene import SceneError
from .storage import atomic_write_bytes

#: Every size of ``refsim reproduce``.  Keys matching :data:`refsim.sweep.RUN_FIELDS`
#: (rtol, max_time, steps, time, init, dt_factor) are passed to every run; None = method default.
PRESETS = {
    "quick": {  # fig6 in about 10 min on a 2-core machine (README has the measured time)
        "methods": ["pd", "sph"],
        "particles": 1600,              # R = w/20 is then 2 lattice spacings
        "seeds": 5,
        "concentrations": [0.0, 0.05, 0.1, 0.15, 0.2, 0.25, 0.3],
        # per-run standard error asked; the figure's error bars are the scatter over the 5 seeds,
        # which at N = 1600 is 4-8 % for PD (the disk arrangement), so a tighter rtol buys little
        "rtol": 0.08,
        "max_time": None,               # method default (a few relaxation times)
        "init": "poiseuille",           # the paper's start; "suspension" biases PD toward (34) (see notes)
        "fig4_concentrations": [0.15, 0.3],
        "fig5_concentrations": [0.0, 0.15, 0.3],
        "fig7_particles": 3200,
        "fig7_seeds": 1,
        "snapshot_concentrations": [0.15, 0.3],
        "snapshot_steps": {"pd": 50, "sph": 0},   # figure 2: after 50 PD steps; figure 3: SPH after equilibration
    },
    "full": {  # the paper's sizes, (30): N = 4e4, 5 seeds; figure 7 also at 8e4
        "methods": ["pd", "sph"],
        "particles": 40000,
        "seeds": 5,
        "concentrations": [0.0, 0.05, 0.1, 0.15, 0.2, 0.25, 0.3],
        "rtol": 0.01,
        "max_time": None,
        "init": "poiseuille",           # the paper's start
        "fig4_concentrations": [0.15, 0.3],
        "fig5_concentrations": [0.0, 0.15, 0.3],
        "fig7_particles": 80000,
        "fig7_seeds": 1,
        "snapshot_concentrations": [0.15, 0.3],
        "snapshot_steps": {"pd": 50, "sph": 0},
    },
}
FIGURES = ("fig4", "fig5", "fig6", "fig7", "snapshots")
FIRST_SEED = 0  # the seed of single-run panels (figures 2-4): sweeps use seeds 0..K-1
NAMES = {"pd": "PD", "sph": "SPH", "analytic": "analytic"}


def _name(m):
    return NAMES.get(m, m)


def _write_csv(path, header, rows) -> None:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for r in rows:
        w.writerow([repr(float(v)) if isinstance(v, (float, np.floating)) else v for v in r])
    atomic_write_bytes(path, buf.getvalue().encode())


def _main_sweep(p, out, particles=None, seeds=None, folder="sweep", failures=None, **executor):
    """Run (or resume) a sweep of the preset; failed runs go to ``failures`` (if a list) and the figure
    is drawn from the others."""
    run = {k: p[k] for k in _sweep.RUN_FIELDS if p.get(k) is not None}
    try:
        _sweep.sweep(p["methods"], p["concentrations"], seeds or p["seeds"], particles=[particles or p["particles"]],
                     out=Path(out) / folder, **executor, **run)
    except _sweep.SweepError as exc:
        if failures is None:
            raise
        failures.append(exc)
    return _sweep.results(Path(out) / folder)


def _caveat(executor):
    return " - SOME RUNS FAILED: the CSV's runs column says how many each point has" \
        if executor.get("failures") else ""


def _runs(items, method, c):
    return [res for kw, res in items if kw["method"] == method and kw["concentration"] == c and res is not None]


def _subset(p, key):
    bad = [c for c in p[key] if c not in p["concentrations"]]
    if bad:
        raise SceneError(key, bad, f"concentrations of the preset's sweep {p['concentrations']}")


# --------------------------------------------------------------------------- figures
def fig4(p, out, **executor):
    """Centre-of-mass velocity against time (figure 4), first seed, at ``fig4_concentrations``."""
    _subset(p, "fig4_concentrations")
    items = _main_sweep(p, out, **executor)
    panels, rows = [], []
    for m in p["methods"]:
        lines = []
        for c in p["fig4_concentrations"]:
            runs = _runs(items, m, c)
            if not runs or "com_velocity" not in runs[0].series:
                continue
            t, v = np.asarray(runs[0].series["time"]), np.asarray(runs[0].series["com_velocity"])
            step = max(1, len(t) // 4000)       # at most ~4000 points per curve in the plot and the CSV
            t, v = t[::step], v[::step]
            lines.append((f"c = {c:g} (placed {runs[0].concentration:.3f})", t, v, runs[0].steady_from_time,
                          runs[0].v_av))
            rows += [(m, c, runs[0].seed, ti, vi) for ti, vi in zip(t, v)]
        panels.append((_name(m), lines))
    plots.com_velocity(panels, Path(out) / "fig4.png",
                       f"Centre-of-mass velocity (figure 4), one run (seed {FIRST_SEED}), N = {p['particles']}; "
                       "dotted: its steady-state mean v_av"
                       + _caveat(executor))
    _write_csv(Path(out) / "fig4.csv", ["method", "concentration", "seed", "time", "com_velocity"], rows)
    return rows


def fig5(p, out, **executor):
    """Time-averaged velocity profiles (figure 5), mean over seeds, with dashed parabolas of the same
    maximum whose zeros are the measured no-slip planes (the fitted parabola's zeros; the channel
    width if they are unknown)."""
    _subset(p, "fig5_concentrations")
    items = _main_sweep(p, out, **executor)
    panels, rows = [], []
    for m in p["methods"]:
        lines = []
        for c in p["fig5_concentrations"]:
            runs = _runs(items, m, c)
            if not runs:
                continue
            w = runs[0].channel_width
            y = np.asarray(runs[0].profile["y"])
            V = np.array([r.profile["v"] for r in runs])
            v, v_std = V.mean(axis=0), (V.std(axis=0, ddof=1) if len(runs) > 1 else np.zeros(len(y)))
            wh = np.nanmean([r.hydrodynamic_width for r in runs])
            wh = wh if np.isfinite(wh) and wh > 0 else w
            vmax = float(v.max())
            par = lambda yy: vmax * (1 - (2 * (yy - w / 2) / wh) ** 2)  # noqa: E731
            yp = np.linspace(w / 2 - wh / 2, w / 2 + wh / 2, 101)
            lines.append((f"c = {c:g}", y / w, v, v_std, yp / w, par(yp)))
            rows += [(m, c, len(runs), yi, vi, si, par(yi), wh) for yi, vi, si in zip(y, v, v_std)]
        panels.append((_name(m), lines))
    K = p["seeds"]
    plots.profiles(panels, Path(out) / "fig5.png",
                   f"Velocity profiles (figure 5), mean +- std over {K} seeds, N = {p['particles']}; "
                   "dashed: parabola of the same maximum" + _caveat(executor))
    _write_csv(Path(out) / "fig5.csv",
               ["method", "concentration", "runs", "y", "v", "v_std", "parabola", "no_slip_width"], rows)
    return rows


def fig6(p, out, stream=None, **executor):
    """Relative viscosity against c (figure 6), mean +- std over seeds, Einstein (1) and fit (34);
    prints the table and the fitted k of 1 + 2c + k c^3."""
    from .theory import einstein, fit34
    stream = stream or sys.stdout
    _main_sweep(p, out, **executor)
    rows = _sweep.summary_rows(_sweep.results(Path(out) / "sweep"))
    K = p["seeds"]
    panels_series, table = [], []
    print(f"figure 6: mu_s(c)/mu_s(0), mean +- std over {K} seeds, N = {p['particles']}", file=stream)
    print(f"{'method':<9}{'c':>6}{'c_placed':>10}{'mu_rel':>9}{'std':>8}{'n':>4}{'einstein':>10}{'fit34':>8}",
          file=stream)
    for k, m in enumerate(p["methods"]):
        sel = [r for r in rows if r["method"] == m]
        for r in sel:
            e, f = einstein(r["concentration"]), fit34(r["concentration"])
            print(f"{_name(m):<9}{r['concentration']:>6.3g}{r['c_placed']:>10.4f}{r['mu_rel']:>9.4f}"
                  f"{r['mu_rel_std']:>8.4f}{r['runs']:>4}{e:>10.4f}{f:>8.4f}", file=stream)
            table.append((m, r["concentration"], r["c_placed"], r["n_particles"], r["runs"], r["mu_rel"],
                          r["mu_rel_std"], r["mu_rel_err"], e, f))
        fit = _sweep.fit_cubic(sel)
        print(f"{_name(m)}: 1 + 2c + k c^3 fit: k = {fit['k']:.4g} +- {fit['k_err']:.2g} (the paper: 28.5)",
              file=stream)
        panels_series.append((f"{_name(m)}, mean $\\pm$ std over {K} seeds",
                              [r["c_placed"] for r in sel], [r["mu_rel"] for r in sel],
                              _nan0([r["mu_rel_std"] for r in sel]), "os^Dv"[k % 5], plots.COLORS.get(m, f"C{k}")))
    plots.relative_viscosity([("", panels_series)], Path(out) / "fig6.png",
                             f"Figure 6: relative viscosity, N = {p['particles']}, {K} seeds"
                             + _caveat(executor))
    _write_csv(Path(out) / "fig6.csv", ["method", "concentration", "c_placed", "n_particles", "runs", "mu_rel",
                                        "mu_rel_std", "mu_rel_err", "einstein", "fit34"], table)
    return table


def _nan0(x):
    x = np.asarray(x, float)
    return np.where(np.isfinite(x), x, 0.0)


def fig7(p, out, **executor):
    """Particle-number doubling check (figure 7): mu_rel at N (mean +- std over the seeds, squares)
    and at 2N (circles: single runs when ``fig7_seeds`` is 1)."""
    _main_sweep(p, out, **executor)
    n2, k2 = p["fig7_particles"], p["fig7_seeds"]
    _main_sweep(p, out, particles=n2, seeds=k2, folder="sweep_2N", **executor)
    panels, table = [], []
    for m in p["methods"]:
        series = []
        for folder, n, k, marker in (("sweep", p["particles"], p["seeds"], "s"), ("sweep_2N", n2, k2, "o")):
            rows = [r for r in _sweep.summary_rows(_sweep.results(Path(out) / folder)) if r["method"] == m]
            what = f"mean $\\pm$ std over {k} seeds" if k > 1 else "single run"
            series.append((f"N = {n}: {what}", [r["c_placed"] for r in rows], [r["mu_rel"] for r in rows],
                           _nan0([r["mu_rel_std"] for r in rows]) if k > 1 else None, marker,
                           "k" if marker == "s" else plots.COLORS.get(m, "C0")))
            table += [(m, n, r["concentration"], r["c_placed"], r["runs"], r["mu_rel"], r["mu_rel_std"])
                      for r in rows]
        panels.append((_name(m), series))
    plots.relative_viscosity(panels, Path(out) / "fig7.png",
                             f"Doubling the particle number (figure 7): squares mean +- std over {p['seeds']} "
                             f"seeds at N = {p['particles']}, {'circles single runs' if k2 == 1 else 'circles mean +- std over %d seeds' % k2} at N = {n2}"
                             + _caveat(executor))
    _write_csv(Path(out) / "fig7.csv",
               ["method", "n_particles", "concentration", "c_placed", "runs", "mu_rel", "mu_rel_std"], table)
    return table


def snapshots(p, out, **_):
    """Particle positions like figures 2 (PD after 50 steps) and 3 (SPH after equilibration):
    built by the method's ``build`` for the first seed, advanced ``snapshot_steps``."""
    import refsim
    from .plugins import get_method
    panels, rows = [], []
    for m in p["methods"]:
        for c in p["snapshot_concentrations"]:
            scene = refsim.make_scene(method=m, concentration=c, n_particles=p["particles"], seed=FIRST_SEED)
            try:
                sim = get_method(m).build(scene, np.random.default_rng(scene.seed))
            except NotImplementedError as exc:
                print(f"snapshots: skipping {m} ({exc})", file=sys.stderr)
                break
            steps = int(p["snapshot_steps"].get(m, 0))
            sim.run(steps)
            x, kind = sim.state.x.copy(), sim.state.kind.copy()
            w = sim.info["channel_width"]
            panels.append((f"{_name(m)}, c = {c:g}, after {steps} steps", x, kind, max(w, sim.box.lx)))
            rows += [(m, c, steps, xi, yi, int(ki)) for (xi, yi), ki in zip(x, kind)]
    if not panels:
        raise SceneError("methods", p["methods"], "a particle method that builds particles (pd, sph)")
    plots.snapshots(panels, Path(out) / "snapshots.png",
                    f"Fluid and proppant particles (figures 2-3), N = {p['particles']}, seed {FIRST_SEED}")
    _write_csv(Path(out) / "snapshots.csv", ["method", "concentration", "steps", "x", "y", "kind"], rows)
    return rows


FIGURE_FUNCS = {"fig4": fig4, "fig5": fig5, "fig6": fig6, "fig7": fig7, "snapshots": snapshots}


def reproduce(figure, preset="quick", out=".", workers=None, scheduler=None):
    """Make ``figure`` (one of :data:`FIGURES` or "all") with ``PRESETS[preset]`` into ``out``."""
    if figure not in FIGURES + ("all",):
        raise SceneError("figure", figure, f"one of {', '.join(FIGURES)}, all")
    if preset not in PRESETS:
        raise SceneError("preset", preset, f"one of {', '.join(PRESETS)}")
    p = PRESETS[preset]
    failures: list = []
    for f in (FIGURES if figure == "all" else (figure,)):
        FIGURE_FUNCS[f](p, out, workers=workers, scheduler=scheduler, failures=failures)
        print(f"wrote {Path(out) / (f + '.png')} and {Path(out) / (f + '.csv')}", file=sys.stderr)
    if failures:
        raise _sweep.SweepError("; ".join(dict.fromkeys(str(e) for e in failures)))


def add_parser(sub) -> None:
    p = sub.add_parser("reproduce", help="the paper's figures 2-7 (PNG + CSV)", description=(
        "Run the sweep a figure needs into DIR/sweep (fig7 also DIR/sweep_2N), resuming an interrupted one, "
        "and write DIR/<fig>.png and DIR/<fig>.csv. figs 4-6 share one sweep; sizes: refsim.reproduce.PRESETS."))
    p.add_argument("figure", choices=FIGURES + ("all",))
    g = p.add_mutually_exclusive_group()
    g.add_argument("--quick", dest="preset", action="store_const", const="quick", help="small, fast (default)")
    g.add_argument("--full", dest="preset", action="store_const", const="full", help="the paper's sizes")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--workers", metavar="P", help="local worker processes (default: number of CPUs)")
    g.add_argument("--scheduler", metavar="ADDRESS", help="address of a Dask scheduler")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.set_defaults(func=cmd_reproduce, preset="quick")


def cmd_reproduce(a) -> int:
    workers = _sweep._count(a.workers, "--workers") if a.workers else None
    try:
        reproduce(a.figure, a.preset, a.out, workers=workers, scheduler=a.scheduler)
    except _sweep.SweepError as exc:
        print(f"refsim: error: {exc}", file=sys.stderr)
        return 3
    return 0


