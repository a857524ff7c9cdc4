"""``refsim reproduce``: the paper's figures 2-7 from sweeps, as PNG plus CSV.

Size: one module on purpose. Each figure of the paper is a short function over the same presets and
sweep folders; together they read as the paper's list of figures, which is what `refsim reproduce` is.

Figures 4, 5 and 6 share one sweep (methods x concentrations x seeds at N particles) in
``DIR/sweep``; figure 7 adds the runs at 2N in ``DIR/sweep_2N``.  Everything goes through
:func:`refsim.sweep.sweep`, so an interrupted ``reproduce`` resumes where it stopped and a
second figure reuses the runs of the first.  The sizes live in :data:`PRESETS` only, assembled from
the methods' parts of them (:func:`assemble_presets`, :mod:`refsim.presets`).
"""
from __future__ import annotations

import copy
import csv
import glob
import io
import json
import math
import sys
from pathlib import Path

import numpy as np

from . import api
from . import plots, registry
from . import sweep as _sweep
from .scene import SceneError
from .storage import atomic_write_bytes
from .analysis import fit_cubic
from .summary import summary_rows, unfinished

def assemble_presets(methods: dict) -> dict:
    """Every size of ``refsim reproduce`` (:data:`PRESETS`) from the methods' parts of it, ``methods`` =
    :func:`refsim.registry.presets` (``{method: MethodPresets}`` in rank order; :mod:`refsim.presets`): a
    method is in a preset's ``methods`` when it has a :class:`~refsim.presets.PresetPart` of it, which
    gives its ``snapshot_steps``, ``rheology_carriers``, ``resolution_particles`` and ``resolution_check``.
    Keys matching :data:`refsim.sweep.RUN_FIELDS` (rtol, max_time, steps, time, init, dt_factor) are
    passed to every run; None = method default."""
    def parts(preset):
        return [(m, copy.deepcopy(p.reproduce[preset])) for m, p in methods.items() if preset in p.reproduce]

    def carriers(preset):
        return [{"method": m, **e} for m, part in parts(preset) for e in part.rheology_carriers]
    return {
        "quick": {  # fig6 in about 10 min on a 2-core machine (README has the measured time)
            "methods": [m for m, _ in parts("quick")],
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
            "snapshot_steps": {m: part.snapshot_steps for m, part in parts("quick")},   # figures 2-3
            # beyond the paper: the power-law carrier (8) at c = 0 against (9)-(13); N = 900 is 30 rows
            "powerlaw_particles": 900,
            "powerlaw_indices": [0.5, 0.7, 1.0, 1.4],
            "powerlaw_forces": 4,          # body forces g0 2^(n (k - 2)), k = 0..3: v_av doubles each time
            "powerlaw_rtol": 0.01,         # the start-up transient left is rtol/4 of v_av
            # beyond the paper: the rheology above c = 0.3, n and M of (13) over a decade of body forces
            # (the method's default g times these factors), fitted seed by seed; N = 1024 has R/a = 1.6
            "rheology_particles": 1024,
            "rheology_concentrations": [0.0, 0.3, 0.4, 0.5],
            "rheology_force_factors": [0.316227766017, 1.0, 3.16227766017],
            "rheology_seeds": 3,
            "rheology_rtol": 0.08,
            "rheology_carriers": carriers("quick"),
        },
        "full": {  # the paper's sizes, (30): N = 4e4, 5 seeds; figure 7 also at 8e4
            "methods": [m for m, _ in parts("full")],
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
            "snapshot_steps": {m: part.snapshot_steps for m, part in parts("full")},
            "powerlaw_particles": 2500,
            "powerlaw_indices": [0.5, 0.7, 1.0, 1.4],
            "powerlaw_forces": 4,
            "powerlaw_rtol": 0.01,
            "rheology_particles": 2500,
            "rheology_concentrations": [0.0, 0.3, 0.35, 0.4, 0.45, 0.5],
            "rheology_force_factors": [0.316227766017, 1.0, 3.16227766017],
            "rheology_seeds": 5,
            "rheology_rtol": 0.03,
            "rheology_carriers": carriers("full"),
        },
        "resolution": {  # figure 7 as a resolution study (issue 13): mu_rel(c) against R/a at R = w/20
            "methods": [m for m, _ in parts("resolution")],
            # R/a = R/w sqrt(N) (the paper's N = 4e4 is R/a = 10)
            "resolution_particles": {m: list(part.resolution_particles) for m, part in parts("resolution")},
            # points of their own concentrations and seeds, off the fit
            "resolution_check": {m: dict(part.resolution_check) for m, part in parts("resolution")
                                 if part.resolution_check is not None},
            "seeds": 3,
            "concentrations": [0.0, 0.15, 0.3],
            "rtol": None,                   # the runs' default stopping rule (rtol 0.03)
            "max_time": None,
            "init": None,
        },
    }


def presets() -> dict:
    """:data:`PRESETS`: assembled from the installed plugins (:func:`assemble_presets`) when first read,
    then kept, so that a change made to it in place (a test's, a notebook's) is what ``reproduce`` runs."""
    if "PRESETS" not in globals():
        globals()["PRESETS"] = assemble_presets(registry.presets())
    return globals()["PRESETS"]


def __getattr__(name):
    """``PRESETS`` (PEP 562): :func:`presets`, so that importing this module loads no plugin."""
    if name == "PRESETS":
        return presets()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


FIGURES = ("fig4", "fig5", "fig6", "fig7", "snapshots", "powerlaw", "rheology")
FIRST_SEED = 0  # the seed of single-run panels (figures 2-4): sweeps use seeds 0..K-1
def _name(m):
    return registry.label(m)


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
    rows = summary_rows(_sweep.results(Path(out) / "sweep"), include_unfinished=p.get("include_unfinished", False))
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
        fit = fit_cubic(sel)
        print(f"{_name(m)}: 1 + 2c + k c^3 fit: k = {fit['k']:.4g} +- {fit['k_err']:.2g} (the paper: 28.5)",
              file=stream)
        panels_series.append((f"{_name(m)}, mean $\\pm$ std over {K} seeds",
                              [r["c_placed"] for r in sel], [r["mu_rel"] for r in sel],
                              plots.nan_to_zero([r["mu_rel_std"] for r in sel]), "os^Dv"[k % 5], registry.color(m, k)))
    band = _oracle_band(stream)
    plots.relative_viscosity([("", panels_series)], Path(out) / "fig6.png",
                             f"Figure 6: relative viscosity, N = {p['particles']}, {K} seeds"
                             + _caveat(executor), band=band)
    _write_csv(Path(out) / "fig6.csv", ["method", "concentration", "c_placed", "n_particles", "runs", "mu_rel",
                                        "mu_rel_std", "mu_rel_err", "einstein", "fit34"], table)
    return table


def _oracle_band(stream):
    """The Stokes oracle's band for figure 6 (committed data, :func:`refsim.oracle.band`), printed;
    None when absent."""
    from .oracle import band
    pts = [b for b in band() if b["n"] > 1]
    if not pts:
        return None
    n = min(b["n"] for b in pts)
    cv = min(b.get("n_coarse", 0) for b in pts)
    how = (f"control-variate mean over {cv} layouts (one R/h = 8 mesh) + the extrapolated difference on {n}"
           if cv else f"mean over {n} layouts")
    print(f"Stokes oracle (steady Stokes flow of fresh layouts, R = w/20, rho_p = 2 rho_f): {how}, +- its "
          "standard error across layouts", file=stream)
    for b in pts:
        extra = f", n_coarse = {b['n_coarse']}" if b.get("n_coarse") else ""
        print(f"  c = {b['c_placed']:.4f}: {b['mu_rel']:.4f} +- {b['stderr']:.4f} (n = {b['n']}{extra}, "
              f"std {b['std']:.3f})", file=stream)
    return (f"Stokes oracle, mean $\\pm$ 2 se over {cv or n} layouts", [b["c_placed"] for b in pts],
            [b["mu_rel"] for b in pts], [b["stderr"] for b in pts])


def _cost(results) -> tuple:
    """``(wall_hours, cpu_hours)`` of a point's runs: the sum of their ``wall_seconds`` (on a shared
    machine an upper bound on their CPU time) and of their ``cpu_seconds`` (the runs that recorded it;
    empty when none did: results of refsim before 60caf49)."""
    wall = sum(float(r.wall_seconds) for r in results) / 3600.0
    cpu = [float(r.cpu_seconds) for r in results if math.isfinite(float(r.cpu_seconds))]
    return wall, (sum(cpu) / 3600.0 if cpu and len(cpu) == len(results) else "")


def _run_error(mu_rel, runs, refs) -> float:
    """The standard error of a ``mu_rel`` of one seed from the runs' own errors: the relative
    ``mu_eff_stderr`` of the runs at c and of the c = 0 reference ``refs``, each of a mean over its runs,
    added in quadrature (nan without a reference)."""
    def rel(rs):
        return math.sqrt(sum((r.mu_eff_stderr / r.mu_eff) ** 2 for r in rs)) / len(rs) if rs else math.nan
    return float(mu_rel * math.hypot(rel(runs), rel(refs)))


def resolution_folder(out, method, n) -> Path:
    """The sweep folder of one (method, N) point of the resolution study: ``DIR/<method>_N<N>``."""
    return Path(out) / f"{method}_N{n}"


def resolution_folders(out, method, n, skipped=None) -> list:
    """Every sweep folder of one (method, N) point that holds a ``sweep.json``: the study's own
    :func:`resolution_folder` and the extra sweeps beside it, ``DIR/<method>_N<N>_<name>`` (e.g. runs
    of other seeds, or runs started from a measured ``start_mu_rel``, which cannot share a sweep with
    the default start); their runs are pooled by concentration, so a c = 0 reference in one serves
    the disks of another.  A folder counts by its ``sweep.json``, not by its name: one whose plan
    has not this method and N, or that cannot be read, is left out (with a list ``skipped``, a
    note for each is appended to it)."""
    base = resolution_folder(out, method, n)
    extra = sorted(q for q in Path(out).glob(f"{glob.escape(base.name)}_*") if q.is_dir() and not q.is_symlink())
    found = []
    for q in [base, *extra]:
        if not (q / _sweep.SWEEP_FILE).exists():
            continue
        try:
            spec = _sweep.read_sweep(q)
        except SceneError as exc:
            why = f"not a readable sweep ({exc})"
        else:
            if method in spec["methods"] and n in spec["particles"]:
                found.append(q)
                continue
            why = (f"its {_sweep.SWEEP_FILE} is a sweep of {', '.join(map(str, spec['methods']))} at N = "
                   f"{', '.join(map(str, spec['particles']))}, not {method} at N = {n}")
        if skipped is not None:
            skipped.append(f"{q} left out of {method} N = {n}: {why}")
    return found


def resolution_items(out, method, n, skipped=None) -> list:
    """The runs of one (method, N) point from its :func:`resolution_folders`: only those of this method
    and N, each run once (the same scene in two folders is one run)."""
    items, seen = [], set()
    for f in resolution_folders(out, method, n, skipped):
        for kw, res in _sweep.results(f):
            key = json.dumps(kw, sort_keys=True, default=str)
            if kw["method"] != method or kw["n_particles"] != n or key in seen:
                continue
            seen.add(key)
            items.append((kw, res))
    return items


def _starts(scenes) -> str:
    """The start profiles of a point's finished runs, e.g. ``poiseuille`` or
    ``poiseuille 2, suspension mu_rel 2.43 1`` (runs of a measured ``start_mu_rel`` pooled in)."""
    count: dict = {}
    for kw in scenes:
        init = kw.get("init") or "poiseuille"
        if kw.get("start_mu_rel") is not None:
            init += f" mu_rel {kw['start_mu_rel']:g}"
        count[init] = count.get(init, 0) + 1
    if len(count) == 1:
        return next(iter(count))
    return ", ".join(f"{k} {v}" for k, v in sorted(count.items()))


def fig7_resolution(p, out, existing=False, stream=None, **executor):
    """Figure 7 as a resolution study: mu_rel(c) against R/a, one sweep folder per (method, N)
    (:func:`resolution_folder`), the approach to R/a -> inf fitted by
    :func:`refsim.analysis.fit_resolution`.  ``existing``: run nothing, draw the finished runs.

    The preset's ``resolution_check`` adds points of their own concentrations and seeds (the paper's
    R/a = 14 at c = 0.3, one seed); a point of one seed has no seed scatter: it is drawn with its
    run's own error and left out of the fit, whose weights are standard errors over seeds.

    Writes ``fig7_resolution.png`` and ``fig7_resolution.csv`` (rows ``point``: mean +- std over
    seeds and the standard error of the mean per (method, N, c) (one seed: its run's error), the start profiles and the cost of
    the runs, ``wall_hours`` and ``cpu_hours`` (:func:`_cost`); rows ``fit``: mu_inf with its
    confidence interval) and prints the table."""
    from .analysis import fit_resolution
    from .theory import einstein, fit34
    stream = stream or sys.stdout
    run = {k: p[k] for k in _sweep.RUN_FIELDS if p.get(k) is not None}
    failures = executor.pop("failures", None)
    points = []          # (method, n, R/a, row)
    for m in p["methods"]:
        check = p.get("resolution_check", {}).get(m, {})
        todo = [(n, p["concentrations"], p["seeds"]) for n in p["resolution_particles"][m]] \
            + [(n, check["concentrations"], check["seeds"]) for n in check.get("particles", [])]
        for n, concentrations, seeds in sorted(todo, reverse=True):     # longest first
            folder = resolution_folder(out, m, n)
            if not existing:
                try:
                    _sweep.sweep([m], concentrations, seeds, particles=[n], out=folder, **executor, **run)
                except _sweep.SweepError as exc:
                    if failures is None:
                        raise
                    failures.append(exc)
            skipped: list = []
            items = resolution_items(out, m, n, skipped)
            for note in skipped:
                print(f"note: {note}", file=stream)
            done = [(kw, r) for kw, r in items if r is not None]
            if not done:
                continue
            ra = float(done[0][1].scene["radius_ratio"]) * round(math.sqrt(n))
            for row in summary_rows(items, include_unfinished=p.get("include_unfinished", False)):
                if row["unfinished"]:
                    print(f"{_name(m)} N = {n}, c = {row['concentration']:g}: {row['unfinished']} run(s) reached "
                          f"max_time, {'kept' if p.get('include_unfinished') else 'left out (--include-unfinished keeps them)'}",
                          file=stream)
                if row["runs"]:
                    used = [(kw, r) for kw, r in done if p.get("include_unfinished") or not unfinished(r)]
                    row["start"] = _starts([kw for kw, r in used if kw["concentration"] == row["concentration"]])
                    runs = [r for kw, r in used if kw["concentration"] == row["concentration"]]
                    row["wall_hours"], row["cpu_hours"] = _cost(      # the cost of every run, kept or not
                        [r for kw, r in done if kw["concentration"] == row["concentration"]])
                    if row["runs"] == 1 and row["concentration"] > 0:       # no seed scatter to use
                        row["mu_rel_err"] = _run_error(row["mu_rel"], runs,
                                                       [r for kw, r in used if kw["concentration"] == 0.0])
                    points.append((m, n, ra, row))
    table, panels = [], []
    print("figure 7 (resolution): mu_s(c)/mu_s(0) against R/a, mean +- std over seeds (se: of the mean)",
          file=stream)
    print(f"{'method':<8}{'N':>7}{'R/a':>6}{'c':>6}{'runs':>5}{'mu_rel':>9}{'std':>8}{'se':>8}", file=stream)
    for m, n, ra, r in sorted(points, key=lambda t: (t[0], t[3]["concentration"], t[1])):
        se = r["mu_rel_std"] / math.sqrt(r["runs"]) if r["runs"] > 1 else r["mu_rel_err"]
        r["mu_rel_se"] = se
        if r["concentration"] > 0:
            print(f"{_name(m):<8}{n:>7}{ra:>6.2g}{r['concentration']:>6.3g}{r['runs']:>5}{r['mu_rel']:>9.4f}"
                  f"{r['mu_rel_std']:>8.4f}{se:>8.4f}", file=stream)
        table.append(("point", m, n, ra, r["concentration"], r["c_placed"], r["runs"], r["mu_rel"],
                      r["mu_rel_std"] if r["runs"] > 1 else "",                     # one seed: no std
                      se, "", "", "", "", "", r["start"], r["wall_hours"], r["cpu_hours"]))
    for c in [c for c in p["concentrations"] if c > 0]:
        series = []
        for k, m in enumerate(p["methods"]):
            pts = sorted([(ra, r) for mm, n, ra, r in points if mm == m and r["concentration"] == c])
            if not pts:
                continue
            one = [q for q in pts if q[1]["runs"] < 2]        # one seed: no seed scatter, off the fit
            pts = [q for q in pts if q[1]["runs"] >= 2]
            if pts:
                ra = np.array([q[0] for q in pts])
                mu = np.array([q[1]["mu_rel"] for q in pts])
                std = np.array([q[1]["mu_rel_std"] for q in pts])
                se = np.array([q[1]["mu_rel_se"] for q in pts])
                fit = None
                ok = np.isfinite(se) & (se > 0) & np.isfinite(mu)
                if np.unique(ra[ok]).size >= 2:
                    fit = fit_resolution(ra[ok], mu[ok], se[ok])
                    print(f"{_name(m)} c = {c:g}: mu_rel -> {fit.mu_inf:.4f} +- {fit.mu_inf_err:.4f} "
                          f"(95 % CI [{fit.ci[0]:.4f}, {fit.ci[1]:.4f}]) as a/R -> 0 from {fit.points} R/a "
                          f"({ra[ok].min():g}-{ra[ok].max():g}); slope b = {fit.b:.3g} +- {fit.b_err:.2g}; "
                          f"fit (34) {float(fit34(c)):.4f}, Einstein {float(einstein(c, dim=2)):.4f}", file=stream)
                    table.append(("fit", m, "", "inf", c, "", fit.points, fit.mu_inf, "", fit.mu_inf_err,
                                  fit.ci[0], fit.ci[1], fit.b, fit.b_err, fit.chi2_dof, "", "", ""))
                series.append((f"{_name(m)}, mean $\\pm$ std over seeds", ra, mu, std,
                               registry.color(m, k), fit))
            if one:
                series.append((f"{_name(m)}, one seed $\\pm$ its own error", np.array([q[0] for q in one]),
                               np.array([q[1]["mu_rel"] for q in one]),
                               np.array([q[1]["mu_rel_se"] for q in one]), registry.color(m, k), None))
        panels.append((c, series))
    if panels:
        plots.resolution(panels, Path(out) / "fig7_resolution.png",
                         "Figure 7 as a resolution study: relative viscosity against a/R (R = w/20), mean +- std "
                         "over seeds; lines and stars: mu_inf + b a/R fitted with 1/se^2 weights, 95 % CI"
                         + (" - SOME RUNS FAILED" if failures else ""))
    _write_csv(Path(out) / "fig7_resolution.csv",
               ["kind", "method", "n_particles", "r_over_a", "concentration", "c_placed", "runs", "mu_rel",
                "mu_rel_std", "mu_rel_se", "ci_low", "ci_high", "slope_b", "slope_b_err", "chi2_dof", "start",
                "wall_hours", "cpu_hours"], table)
    return table


def fig7(p, out, existing=False, **executor):
    """Particle-number doubling check (figure 7): mu_rel at N (mean +- std over the seeds, squares)
    and at 2N (circles: single runs when ``fig7_seeds`` is 1); with the ``resolution`` preset, the
    resolution study of :func:`fig7_resolution`."""
    if "resolution_particles" in p:
        return fig7_resolution(p, out, existing=existing, **executor)
    _main_sweep(p, out, **executor)
    n2, k2 = p["fig7_particles"], p["fig7_seeds"]
    _main_sweep(p, out, particles=n2, seeds=k2, folder="sweep_2N", **executor)
    panels, table = [], []
    for m in p["methods"]:
        series = []
        for folder, n, k, marker in (("sweep", p["particles"], p["seeds"], "s"), ("sweep_2N", n2, k2, "o")):
            rows = [r for r in summary_rows(_sweep.results(Path(out) / folder)) if r["method"] == m]
            what = f"mean $\\pm$ std over {k} seeds" if k > 1 else "single run"
            series.append((f"N = {n}: {what}", [r["c_placed"] for r in rows], [r["mu_rel"] for r in rows],
                           plots.nan_to_zero([r["mu_rel_std"] for r in rows]) if k > 1 else None, marker,
                           "k" if marker == "s" else registry.color(m)))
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
    from .registry import get_method
    panels, rows = [], []
    for m in p["methods"]:
        for c in p["snapshot_concentrations"]:
            scene = api.make_scene(method=m, concentration=c, n_particles=p["particles"], seed=FIRST_SEED)
            try:
                sim = get_method(m).build(scene, np.random.default_rng(scene.seed))
            except NotImplementedError as exc:
                print(f"snapshots: skipping {m} ({exc})", file=sys.stderr)
                break
            steps = int(p["snapshot_steps"].get(m, 0))
            sim.run(steps)
            x, kind = sim.state.x.copy(), sim.state.kind.copy()
            w = sim.info.channel_width
            panels.append((f"{_name(m)}, c = {c:g}, after {steps} steps", x, kind, max(w, sim.box.lx)))
            rows += [(m, c, steps, xi, yi, int(ki)) for (xi, yi), ki in zip(x, kind)]
    if not panels:
        raise SceneError("methods", p["methods"], f"a particle method that builds particles "
                         f"({', '.join(registry.particle_methods())})")
    plots.snapshots(panels, Path(out) / "snapshots.png",
                    f"Fluid and proppant particles (figures 2-3), N = {p['particles']}, seed {FIRST_SEED}")
    _write_csv(Path(out) / "snapshots.csv", ["method", "concentration", "steps", "x", "y", "kind"], rows)
    return rows


def powerlaw_method() -> tuple:
    """``(method, power_law)`` of the first installed method (by rank) that runs the power-law carrier
    study (its :attr:`refsim.presets.MethodPresets.power_law`); SceneError when none does."""
    for m, presets_of_m in registry.presets().items():
        if presets_of_m.power_law is not None:
            return m, presets_of_m.power_law
    raise SceneError("figure", "powerlaw", "an installed method that runs the power-law carrier study "
                     "(refsim.presets.MethodPresets.power_law)")


def powerlaw(p, out, stream=None, **executor):
    """Beyond the paper: channel flow of a power-law carrier (8) at c = 0 by :func:`powerlaw_method`
    (the built-ins: SPH) for each behaviour index of ``powerlaw_indices``, at ``powerlaw_forces`` body
    forces (v_av doubling from one to the next), one sweep per n in ``DIR/powerlaw_n<n>``.  Draws the
    profiles with (9) and ln v_av against ln f_p with the fit of (13), and prints n and M recovered
    against the prescribed ones."""
    from .analysis import fit_power_law
    from .theory import poiseuille_profile, v_average, v_max
    stream = stream or sys.stdout
    method, power_law = powerlaw_method()
    failures = executor.pop("failures", None)
    N = p["powerlaw_particles"]
    n_side = int(round(math.sqrt(N)))
    run = {"rtol": p["powerlaw_rtol"]}
    profiles, fluxes, table = [], [], []
    print(f"power-law carrier (8), {_name(method)}, c = 0, N = {N}: n and M of (13) fitted to v_av at "
          f"{p['powerlaw_forces']} body forces", file=stream)
    print(f"{'n':>6}{'n_fit':>9}{'+-':>7}{'M':>11}{'M_fit':>11}{'+-':>9}{'rms(9)/v_m':>12}{'v_av/(10)-1':>13}",
          file=stream)
    for n in p["powerlaw_indices"]:
        base = api.make_scene(method=method, n_particles=N, carrier="power-law", behavior_index=n)
        M, g0 = power_law(base)
        M = float(f"{M:.12g}")
        forces = [float(f"{g0 * 2.0 ** (n * (k - (p['powerlaw_forces'] // 2))):.12g}")
                  for k in range(p["powerlaw_forces"])]
        folder = Path(out) / f"powerlaw_n{n:g}"
        try:
            _sweep.sweep([method], [0.0], 1, particles=[N], body_forces=forces, out=folder, carrier="power-law",
                         behavior_index=n, consistency=M, n_layers=n_side, **executor, **run)
        except _sweep.SweepError as exc:
            if failures is None:
                raise
            failures.append(exc)
        done = [r for _, r in _sweep.results(folder) if r is not None]
        if len(done) < 2:
            continue
        done.sort(key=lambda r: r.f_p)
        w = done[0].channel_width
        f_p = np.array([r.f_p for r in done])
        v = np.array([r.v_av for r in done])
        exact = np.array([v_average(f, w, M, n) for f in f_p])
        fit = fit_power_law(f_p, v, w) if len(done) >= 3 else None
        ref = min(done, key=lambda r: abs(r.f_p - done[0].density * g0))
        y = np.asarray(ref.profile["y"])
        vp = np.asarray(ref.profile["v"])
        vm = float(v_max(ref.f_p, w, M, n))
        ve = poiseuille_profile(y - w / 2, w, ref.f_p, M, n)
        rms = float(np.sqrt(np.mean((vp - ve) ** 2)) / vm)
        dev = float(np.max(np.abs(v / exact - 1)))
        if fit is not None:
            print(f"{n:>6.3g}{fit.n:>9.4f}{fit.n_err:>7.4f}{M:>11.5g}{fit.M:>11.5g}{fit.M_err:>9.2g}{rms:>12.4f}"
                  f"{dev:>13.4f}", file=stream)
            table.append(("fit", n, M, "", "", "", "", fit.n, fit.n_err, fit.M, fit.M_err, rms, dev))
        profiles.append((n, y / w, vp / vm, ve / vm))
        fluxes.append((n, f_p, v, exact, fit))
        table += [("profile", n, M, ref.f_p, yi / w, vi, ei, "", "", "", "", "", "") for yi, vi, ei in zip(y, vp, ve)]
        table += [("flux", n, M, f, "", vv, ee, "", "", "", "", "", "") for f, vv, ee in zip(f_p, v, exact)]
    if profiles:
        plots.power_law(profiles, fluxes, Path(out) / "powerlaw.png",
                        f"Power-law carrier (8) in {_name(method)}, c = 0, N = {N}: profiles against (9) (lines) and v_av "
                        "against f_p with the fit of (13)" + (" - SOME RUNS FAILED" if failures else ""))
    _write_csv(Path(out) / "powerlaw.csv", ["kind", "behavior_index", "consistency", "f_p", "y_over_w", "v",
                                            "exact", "n_fit", "n_fit_err", "M_fit", "M_fit_err", "rms_profile",
                                            "max_v_av_deviation"], table)
    return table


def _carrier_folder(entry) -> str:
    name = f"rheology_{entry['method']}"
    if entry.get("carrier", "newtonian") != "newtonian":
        name += f"_{entry['carrier']}_n{entry['behavior_index']:g}"
    return name


def _default_body_force(method, n_particles, **carrier) -> tuple[float, dict]:
    """The method's own body force per unit mass at N (what a scene without ``body_force`` gets):
    f_p / rho_s of a one-step run at c = 0, where rho_s = rho_f; and the carrier fields to sweep with.
    A power-law carrier without a consistency gets the one of that run, fixed: its default M is matched
    to the wall stress of each body force (the Newtonian wall viscosity), which would make every
    body force its own fluid and (13) return n = 1."""
    res = api.run(method=method, n_particles=n_particles, concentration=0.0, steps=1, **carrier)
    if carrier.get("carrier", "newtonian") != "newtonian" and carrier.get("consistency") is None:
        carrier = dict(carrier, consistency=float(f"{res.parameters['consistency']:.12g}"))
    return float(res.f_p / res.density), carrier


def rheology(p, out, stream=None, **executor):
    """Beyond the paper: the suspension's rheology above c = 0.3.  For each entry of
    ``rheology_carriers`` (a method, and for SPH optionally a power-law carrier) one sweep in
    ``DIR/rheology_<method>[...]`` over ``rheology_concentrations`` x the method's default body force
    times ``rheology_force_factors`` (a decade; an entry may bring its own ``force_factors``) x seeds; (13) fitted seed by seed
    (:func:`refsim.summary.fits`), n(c) and M(c) with their 95 % intervals over seeds, the Peclet and
    Reynolds numbers of the points, and the relative viscosity M_s gamma^(n_s - 1) / (M_f gamma^(n_f - 1))
    at one shear rate, the carrier's wall shear rate at the default body force (M alone is not
    comparable once n differs from the carrier's: its units change).  Writes ``rheology.png`` and
    ``rheology.csv``."""
    from .analysis import interval_over_seeds
    from .summary import fits, range_text
    stream = stream or sys.stdout
    failures = executor.pop("failures", None)
    N = p["rheology_particles"]
    run = {"rtol": p["rheology_rtol"]}
    series, table = [], []
    print(f"rheology (13), N = {N}: n and M fitted seed by seed over body forces g0 x "
          f"{', '.join(f'{x:.3g}' for x in p['rheology_force_factors'])}; mean [95 % interval] over "
          f"{p['rheology_seeds']} seeds", file=stream)
    print(f"{'method':<22}{'c':>6}{'seeds':>6}{'n':>8}{'  n interval':<20}{'mu_rel':>9}{'  mu_rel interval':<22}"
          f"{'Pe':>16}{'Re':>14}   (mu_rel = mu_s / mu_f at the carrier's wall shear rate at g0)", file=stream)
    for k, entry in enumerate(p["rheology_carriers"]):
        m = entry["method"]
        carrier = {key: v for key, v in entry.items() if key not in ("method", "force_factors")}
        g0, carrier = _default_body_force(m, N, **carrier)
        forces = [float(f"{g0 * x:.12g}") for x in entry.get("force_factors", p["rheology_force_factors"])]
        folder = Path(out) / _carrier_folder(entry)
        try:
            _sweep.sweep([m], p["rheology_concentrations"], p["rheology_seeds"], particles=[N], body_forces=forces,
                         out=folder, **executor, **run, **carrier)
        except _sweep.SweepError as exc:
            if failures is None:
                raise
            failures.append(exc)
        spec = _sweep.read_sweep(folder)
        items = _sweep.results(folder, spec)
        res = fits(spec, summary_rows(items, with_body_force=True), items=items)
        entries = sorted((f for f in res["power_law"] if f.get("seeds")), key=lambda f: f["concentration"])
        ref = next((f for f in entries if f["concentration"] == 0.0), None)
        if ref is None:
            continue
        # M of a suspension whose n differs from the carrier's has other units: compare viscosities
        # M gamma^(n - 1) at one shear rate, the carrier's wall shear rate at the default body force
        w = float(np.mean([r.channel_width for _, r in items if r is not None]))
        f_ref = float(np.median([r.f_p for kw, r in items if r is not None and kw["concentration"] == 0.0]))
        gamma_ref = (0.5 * f_ref * w / ref["M_seeds"]) ** (1.0 / ref["n_seeds"])
        mu_f = float(np.exp(np.mean([math.log(M * gamma_ref ** (n - 1.0))
                                     for n, M in zip(ref["n_per_seed"], ref["M_per_seed"])])))
        label = registry.label(m) + ("" if not carrier else f", power-law carrier n = {carrier['behavior_index']:g}")
        cs, ns, nlo, nhi, ms, mlo, mhi = ([] for _ in range(7))
        for f in entries:
            per_seed = [M * gamma_ref ** (n - 1.0) / mu_f for n, M in zip(f["n_per_seed"], f["M_per_seed"])]
            iv = interval_over_seeds(per_seed, log=True)
            pe, re_ = f.get("peclet_range"), f.get("reynolds_range")
            pe_txt, re_txt = range_text(pe, athermal=True), range_text(re_)
            print(f"{label:<22}{f['concentration']:>6.3g}{f['seeds']:>6}{f['n_seeds']:>8.3f}"
                  f"  [{f['n_lo']:.3f}, {f['n_hi']:.3f}]{'':<2}{iv.mean:>9.3f}  [{iv.lo:.3f}, {iv.hi:.3f}]{'':<4}"
                  f"{pe_txt:>16}{re_txt:>14}", file=stream)
            table.append((m, entry.get("carrier", "newtonian"), entry.get("behavior_index", 1.0), N,
                          f["concentration"], f["seeds"], f["n_seeds"], f["n_lo"], f["n_hi"], f["M_seeds"], f["M_lo"],
                          f["M_hi"], gamma_ref, iv.mean, iv.lo, iv.hi, *(pe or ("", "")), *(re_ or ("", ""))))
            cs.append(f["concentration"])
            ns.append(f["n_seeds"])
            nlo.append(max(f["n_lo"], -1.0))
            nhi.append(min(f["n_hi"], 5.0))
            ms.append(iv.mean)
            mlo.append(iv.lo)
            mhi.append(iv.hi)
        series.append((label, cs, ns, (nlo, nhi), ms, (mlo, mhi), registry.color(m, k), "osd^v"[k % 5]))
    if series:
        plots.rheology(series, Path(out) / "rheology.png",
                       f"Suspension rheology from (13), N = {N}, {p['rheology_seeds']} seeds per point"
                       + (" - SOME RUNS FAILED" if failures else ""))
    _write_csv(Path(out) / "rheology.csv", ["method", "carrier", "carrier_n", "n_particles", "concentration", "seeds",
                                             "n", "n_lo", "n_hi", "M", "M_lo", "M_hi", "gamma_ref", "mu_rel",
                                             "mu_rel_lo", "mu_rel_hi", "peclet_min", "peclet_max", "reynolds_min",
                                             "reynolds_max"], table)
    return table


FIGURE_FUNCS = {"fig4": fig4, "fig5": fig5, "fig6": fig6, "fig7": fig7, "snapshots": snapshots, "powerlaw": powerlaw,
                "rheology": rheology}


def reproduce(figure, preset="quick", out=".", workers=None, scheduler=None, existing=False,
              include_unfinished=False):
    """Make ``figure`` (one of :data:`FIGURES` or "all") with ``PRESETS[preset]`` into ``out``.

    The ``resolution`` preset makes figure 7 only (:func:`fig7_resolution`); ``existing`` draws
    it from the finished runs without running anything (a study committed under ``studies/``).
    ``include_unfinished``: keep runs that reached their time cap in the means of figures 6 and 7
    (:func:`refsim.summary.summary_rows`; by default they are left out and counted)."""
    if figure not in FIGURES + ("all",):
        raise SceneError("figure", figure, f"one of {', '.join(FIGURES)}, all")
    if preset not in presets():
        raise SceneError("preset", preset, f"one of {', '.join(presets())}")
    p = dict(presets()[preset], include_unfinished=bool(include_unfinished))
    if "resolution_particles" in p and figure != "fig7":
        raise SceneError("figure", figure, "fig7 (the resolution preset is a study of figure 7)")
    if existing and "resolution_particles" not in p:
        raise SceneError("existing", existing, "the resolution preset (--resolution)")
    failures: list = []
    for f in (FIGURES if figure == "all" else (figure,)):
        kw = {"existing": existing} if f == "fig7" else {}
        FIGURE_FUNCS[f](p, out, workers=workers, scheduler=scheduler, failures=failures, **kw)
        name = "fig7_resolution" if "resolution_particles" in p else f
        print(f"wrote {Path(out) / (name + '.png')} and {Path(out) / (name + '.csv')}", file=sys.stderr)
    if failures:
        raise _sweep.SweepError("; ".join(dict.fromkeys(str(e) for e in failures)))
