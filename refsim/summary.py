"""The summary of a sweep: one row per (method, c, N, body force) over seeds, its CSV and table, and
the fits of ``refsim fit`` (the cubic (34) and the power law (13)).

Relative viscosity (figure 6): for one run ``mu_rel = mu_eff(c, seed) / <mu_eff(0)>``, the
reference being the mean over seeds at c = 0 of the same method, N and body force.  ``mu_rel`` and
``mu_rel_std`` are the mean and sample standard deviation over seeds, the paper's error bars;
``mu_rel_err`` is the standard error of that mean including the uncertainty of the c = 0 reference
(0 at c = 0, where the ratio is 1 by definition).  Every error is across seeds (independent disk
layouts), never across the correlated samples of one run; ``runs`` is the n of each mean.

A run that stopped at its time cap before the asked accuracy (``stopped_because`` "reached
max_time ...") is *unfinished*: its mean may still hold the start-up transient or a slow
rearrangement.  By default it is left out of every mean and counted in ``unfinished``;
``include_unfinished=True`` (the CLI's ``--include-unfinished``) keeps it, and ``unfinished`` then
counts the ones kept.
"""
from __future__ import annotations

import csv
import io
import itertools
import math
import sys

import numpy as np

from . import theory
from .analysis import fit_cubic, fit_power_law, interval_over_seeds, mean_std_over_seeds
from .storage import atomic_write_bytes

COLUMNS = ("method", "concentration", "n_particles", "body_force", "runs", "unfinished", "mu_rel", "mu_rel_std",
           "mu_rel_err", "mu_eff", "mu_eff_std", "v_av", "v_av_std", "parabola_deviation",
           "c_placed", "channel_width", "f_p", "peclet", "reynolds")


def _stats(x):
    x = np.asarray(x, float)
    if not x.size:
        return float("nan"), float("nan")
    return float(x.mean()), (float(x.std(ddof=1)) if x.size > 1 else float("nan"))


def unfinished(res) -> bool:
    """Whether a run stopped at its time cap before the asked accuracy (see the module docstring)."""
    return res is not None and str(getattr(res, "stopped_because", "")).startswith("reached max_time")


def summary_rows(items, with_body_force=False, include_unfinished=False) -> list:
    """Summary rows (see the module docstring) from ``[(scene_kwargs, Result or None)]``; unfinished
    runs left out unless ``include_unfinished``."""
    groups: dict = {}
    n_unfinished: dict = {}
    for kw, res in items:
        if unfinished(res):
            key = (kw["method"], kw["n_particles"], kw["body_force"], kw["concentration"])
            n_unfinished[key] = n_unfinished.get(key, 0) + 1
            if not include_unfinished:
                res = None
        groups.setdefault((kw["method"], kw["n_particles"], kw["body_force"]), {}) \
              .setdefault(kw["concentration"], []).append(res)
    rows = []
    for (m, n, g), by_c in groups.items():
        ref_runs = [r for r in by_c.get(0.0, []) if r is not None]
        mu0 = np.array([r.mu_eff for r in ref_runs])
        ref, ref_std = _stats(mu0)
        ref_sem = ref_std / math.sqrt(len(mu0)) if len(mu0) else float("nan")
        for c in sorted(by_c):
            runs = [r for r in by_c[c] if r is not None]
            mu = np.array([r.mu_eff for r in runs])
            if len(runs) and np.isfinite(ref):
                st = mean_std_over_seeds(mu / ref)
                rel, rel_std = st.mean, st.std
            else:
                rel = rel_std = float("nan")
            mu_mean, mu_std = _stats(mu)
            sem = mu_std / math.sqrt(len(mu)) if len(mu) else float("nan")
            err = 0.0 if c == 0.0 else rel * math.hypot(sem / mu_mean, ref_sem / ref)
            row = {"method": m, "concentration": c, "n_particles": n, "body_force": g, "runs": len(runs),
                   "unfinished": n_unfinished.get((m, n, g, c), 0), "mu_rel": rel, "mu_rel_std": rel_std, "mu_rel_err": err, "mu_eff": mu_mean,
                   "mu_eff_std": mu_std}
            row["v_av"], row["v_av_std"] = _stats([r.v_av for r in runs])
            row["parabola_deviation"] = _stats([r.parabola_deviation for r in runs])[0]
            row["c_placed"] = _stats([r.concentration for r in runs])[0]
            row["channel_width"] = _stats([r.channel_width for r in runs])[0]
            row["f_p"] = _stats([r.f_p for r in runs])[0]
            # no disks (c = 0), no rotational Peclet number: None (an empty CSV cell)
            row["peclet"] = float(np.mean([_peclet(r, ref) for r in runs])) if c > 0 and runs else None
            row["reynolds"] = _stats([_reynolds(r) for r in runs])[0]
            if not with_body_force:
                row.pop("body_force")
            rows.append(row)
    return rows


def _peclet(r, mu_f) -> float:
    """Rotational Peclet number of the disks of run ``r`` at the wall shear rate of its suspension
    (:func:`refsim.theory.peclet`; kT from the method's parameters, none: athermal, inf)."""
    try:
        w, R = float(r.channel_width), float(r.scene["radius_ratio"]) * float(r.channel_width)
        gamma_w = theory.wall_shear_rate(r.f_p, w, r.mu_eff)
        return float(theory.peclet(gamma_w, R, mu_f, float(r.parameters.get("kT", 0.0))))
    except (KeyError, TypeError, ValueError):
        return float("nan")


def _reynolds(r) -> float:
    """Bulk Reynolds number rho_s v_av w / mu_eff of run ``r`` (inertia negligible well below 1 per disk:
    the particle Reynolds number is this times (R / w)^2)."""
    try:
        return float(r.density * r.v_av * r.channel_width / r.mu_eff) if r.mu_eff > 0 else float("nan")
    except (TypeError, ZeroDivisionError):
        return float("nan")


def write_csv(path, rows) -> None:
    """Write summary rows to ``path`` atomically (floats in full precision, a default body force as
    ``default``, a value that does not exist, e.g. the Peclet number at c = 0, as an empty cell)."""
    cols = [c for c in COLUMNS if not rows or c in rows[0]]
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=cols, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: (repr(float(v)) if isinstance(v, float) else
                        ("default" if k == "body_force" else "") if v is None else v) for k, v in r.items()})
    atomic_write_bytes(path, buf.getvalue().encode())


def print_summary(rows, stream=None, include_unfinished=False) -> None:
    stream = stream or sys.stdout
    print("mu_rel: mean and std over the n = runs seeds; err: standard error of that mean across seeds, "
          "the c = 0 reference's included", file=stream)
    print(f"{'method':<9}{'c':>6}{'N':>8}{'runs':>5}{'mu_rel':>10}{'std':>9}{'err':>9}{'mu_eff':>11}"
          f"{'v_av':>11}", file=stream)
    for r in rows:
        g = f"  g = {r['body_force']:g}" if r.get("body_force") is not None else ""
        u = r.get("unfinished", 0)
        flag = (f"  ({u} unfinished {'kept' if include_unfinished else 'left out'})" if u else "")
        print(f"{r['method']:<9}{r['concentration']:>6.3g}{r['n_particles']:>8}{r['runs']:>5}{r['mu_rel']:>10.4f}"
              f"{r['mu_rel_std']:>9.4f}{r['mu_rel_err']:>9.4f}{r['mu_eff']:>11.5g}{r['v_av']:>11.5g}{g}{flag}",
              file=stream)


def fits(spec: dict, rows: list, items=None, confidence: float = 0.95) -> dict:
    """The fits of ``refsim fit`` from a sweep's spec and its :func:`summary_rows` (with body force):
    ``{"cubic": [...], "power_law": [...]}``: the cubic (34) per (method, N, g)
    (:func:`refsim.analysis.fit_cubic`) and, where body forces were swept, the power law (13) per
    (method, N, c) (:func:`refsim.analysis.fit_power_law`) through the seed means, weighted by their
    scatter.  Given the runs (``items``, ``[(scene_kwargs, Result)]``), each power-law entry also holds
    the fit of every seed on its own (the same disk arrangement at every body force, so the seed's
    arrangement drops out of its slope) and their mean with a Student-t interval at ``confidence``
    over seeds (``n_seeds``, ``n_lo``, ``n_hi``, ``M_seeds``, ``M_lo``, ``M_hi``: M geometric), with the
    range of Peclet and Reynolds numbers of its points."""
    cubic, power = [], []
    for m, n, g in itertools.product(spec["methods"], spec["particles"], spec["body_forces"]):
        sel = [r for r in rows if (r["method"], r["n_particles"], r["body_force"]) == (m, n, g)]
        cubic.append({"method": m, "n_particles": n, "body_force": g, **fit_cubic(sel)})
    if len(spec["body_forces"]) > 1:
        for m, n, c in itertools.product(spec["methods"], spec["particles"], spec["concentrations"]):
            sel = [r for r in rows if (r["method"], r["n_particles"], r["concentration"]) == (m, n, c)
                   and r["runs"] and np.isfinite(r["v_av"])]
            entry = {"method": m, "n_particles": n, "concentration": c, "points": len(sel)}
            err = np.array([r["v_av_std"] / math.sqrt(r["runs"]) for r in sel])
            v_err = err if len(sel) and np.all(np.isfinite(err)) and np.all(err > 0) else None
            try:
                f = fit_power_law([r["f_p"] for r in sel], [r["v_av"] for r in sel],
                                  float(np.mean([r["channel_width"] for r in sel])), v_err=v_err)
                entry.update(n=f.n, n_err=f.n_err, M=f.M, M_err=f.M_err, weighted=v_err is not None)
            except ValueError as exc:
                entry.update(error=str(exc))
            for key in ("peclet", "reynolds"):
                vals = [r[key] for r in sel if r.get(key) is not None and not np.isnan(r[key])]
                entry[f"{key}_range"] = (min(vals), max(vals)) if vals else None
            if items is not None:
                entry.update(_seed_fits([res for kw, res in items if res is not None and
                                         (kw["method"], kw["n_particles"], kw["concentration"]) == (m, n, c)],
                                        confidence))
            power.append(entry)
    return {"cubic": cubic, "power_law": power}


def range_text(rng, athermal: bool = False) -> str:
    """A ``(lo, hi)`` range of a power-law entry (``peclet_range``, ``reynolds_range``) as table text:
    ``-`` when there is none, ``athermal (inf)`` for an infinite Peclet number."""
    if not rng:
        return "-"
    if athermal and rng[0] == float("inf"):
        return "athermal (inf)"
    return f"{rng[0]:.3g}-{rng[1]:.3g}"


def _seed_fits(runs, confidence) -> dict:
    """(13) fitted seed by seed over the body forces of ``runs``, and the interval over seeds."""
    by_seed: dict = {}
    for r in runs:
        by_seed.setdefault(int(r.seed), []).append(r)
    ns, Ms = [], []
    for seed in sorted(by_seed):
        rs = by_seed[seed]
        if len({r.f_p for r in rs}) < 2:
            continue
        v_err = np.array([r.v_av_stderr for r in rs])
        try:
            f = fit_power_law([r.f_p for r in rs], [r.v_av for r in rs], float(np.mean([r.channel_width for r in rs])),
                              v_err=v_err if np.all(np.isfinite(v_err)) and np.all(v_err > 0) else None)
        except ValueError:
            continue
        ns.append(f.n)
        Ms.append(f.M)
    if not ns:
        return {"seeds": 0}
    n_iv, M_iv = interval_over_seeds(ns, confidence), interval_over_seeds(Ms, confidence, log=True)
    return {"seeds": len(ns), "n_seeds": n_iv.mean, "n_std": n_iv.std, "n_lo": n_iv.lo, "n_hi": n_iv.hi,
            "M_seeds": M_iv.mean, "M_lo": M_iv.lo, "M_hi": M_iv.hi, "confidence": confidence,
            "n_per_seed": ns, "M_per_seed": Ms}
