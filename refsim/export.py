"""Writing a sweep's fits as the viscosity correlation of :mod:`refsim.correlation` (``refsim fit SWEEP
--export FILE.json``): the JSON document of its schema and a CSV beside it."""
from __future__ import annotations

import csv
import io
import math
import os
from pathlib import Path

import numpy as np

from . import api
from . import sweep as sw
from .correlation import (
    CSV_COLUMNS,
    CUBIC_MODEL,
    DESCRIPTION,
    POWER_LAW_MODEL,
    SCHEMA,
    SCHEMA_VERSION,
    _finite,
)
from .scene import SceneError
from .storage import _is_regular, atomic_write_bytes, atomic_write_json
from .version import __version__


def check_export_path(path) -> Path:
    """Validate the target of ``--export`` before any work; raises :class:`refsim.SceneError` (exit 2).

    It must end in ``.json``, not be a folder, and lie in an existing folder this process may write to;
    the CSV beside it (same stem, ``.csv``) must not be a folder either."""
    p = Path(path)
    if p.suffix.lower() != ".json" or not p.stem:
        raise SceneError("--export", str(path), "a file name ending in .json (the CSV is written beside it)")
    if p.is_dir():
        raise SceneError("--export", str(path), "a file (a folder of that name exists)")
    parent = p.parent
    if not parent.exists():
        raise SceneError("--export", str(path), f"a file in an existing folder ({parent} does not exist)")
    if not parent.is_dir():
        raise SceneError("--export", str(path), f"a file in a folder ({parent} is a file)")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise SceneError("--export", str(path), f"a file in a folder you can write to ({parent} is not writable)")
    csv_path = p.with_suffix(".csv")
    if csv_path.is_dir():
        raise SceneError("--export", str(path), f"a name whose CSV {csv_path} is not a folder")
    if (csv_path.exists() or csv_path.is_symlink()) and not _is_export_csv(csv_path):
        raise SceneError("--export", str(path), f"a name whose CSV {csv_path} is not another file: it exists and is "
                         "no refsim export (move it, or choose another name)")
    return p


def _is_export_csv(path) -> bool:
    """``path`` is a regular file (not a link) starting with the header line refsim's export CSV has."""
    if not _is_regular(path):
        return False
    head = ",".join(CSV_COLUMNS) + "\n"
    try:
        with open(path, "rb") as fh:
            return fh.read(len(head)).decode("utf-8", "replace") == head
    except OSError:
        return False


def _f(x):
    """A float, or None for a missing / non-finite value (the JSON has no NaN)."""
    return float(x) if _finite(x) else None


def _range(values):
    vals = [float(v) for v in values if _finite(v)]
    return (min(vals), max(vals)) if vals else (None, None)


def _carrier(spec, results) -> dict:
    fields = spec.get("fields", {})
    kind = fields.get("carrier", "newtonian")
    if kind != "power-law":
        return {"type": kind}
    used = sorted({float(r.parameters["consistency"]) for r in results
                   if r is not None and _finite(r.parameters.get("consistency"))})
    given = fields.get("consistency")
    return {"type": kind, "behavior_index": float(fields.get("behavior_index", 1.0)),
            "consistency": float(given) if given is not None else (used[0] if len(used) == 1 else None),
            "consistency_from": "scene" if given is not None else "method default (wall-matched, "
                                "refsim.theory.wall_matched_consistency)",
            "consistency_used": used}


def _radius_ratio(results, kws) -> float:
    for r in results:
        if r is not None and _finite(r.scene.get("radius_ratio")):
            return float(r.scene["radius_ratio"])
    return float(api.make_scene(**kws[0]).radius_ratio)


def build(sweep_dir, fits=None, notes=None, include_unfinished=False) -> dict:
    """The export document of the sweep in ``sweep_dir`` (``fits``: :func:`refsim.sweep.fit_sweep`'s
    answer, computed if not given).  Fits that could not be made are left out and told in ``notes``."""
    notes = [] if notes is None else notes
    spec = sw.read_sweep(sweep_dir)
    if fits is None:
        fits = sw.fit_sweep(sweep_dir, include_unfinished=include_unfinished)
        notes.extend(sw.dropped_notes(fits.get("dropped", [])))
    items = sw.results(sweep_dir, spec)
    rows = sw.summary_rows(items, with_body_force=True, include_unfinished=include_unfinished)
    groups: dict = {}
    for kw, res in items:
        groups.setdefault((kw["method"], kw["n_particles"], kw["body_force"]), []).append((kw, res))

    def meta(m, n, keys):
        its = [it for k in keys for it in groups.get(k, [])]
        rr = _radius_ratio([r for _, r in its], [kw for kw, _ in its])
        return {"method": m, "n_particles": int(n), "radius_ratio": rr,
                "resolution_R_over_a": rr * round(math.sqrt(n)), "carrier": _carrier(spec, [r for _, r in its])}

    rel = []
    for f in fits["cubic"]:
        m, n, g = f["method"], f["n_particles"], f["body_force"]
        label = f"{m}, N = {n}" + ("" if g is None else f", g = {g:g}")
        if not _finite(f["k"]):
            notes.append(f"{label}: no fit of k (no finished runs at c > 0 with a c = 0 reference), not exported")
            continue
        sel = sorted((r for r in rows if (r["method"], r["n_particles"], r["body_force"]) == (m, n, g)
                      and r["runs"]), key=lambda r: r["concentration"])
        used = [r for r in sel if r["concentration"] > 0 and _finite(r["mu_rel"])]
        ref = [r for r in sel if r["concentration"] == 0.0]
        k, k_err = float(f["k"]), _f(f["k_err"])
        if k_err is None:
            notes.append(f"{label}: k has no standard error ({f['dof']} degrees of freedom)")
        entry = meta(m, n, [(m, n, g)])
        entry.update({
            "body_force": None if g is None else float(g),
            "body_force_note": "the method's default body force" if g is None else "the swept body force g",
            "model": {
                "name": CUBIC_MODEL,
                "formula": "mu_s/mu_f = 1 + 2*c + k*c**3",
                "note": "the form of eq. (34) of the paper (k = 28.5 there); 2c is Einstein's 2D term (1), "
                        "fixed; mu_f is the c = 0 viscosity of the same method, N and body force",
                "parameters": {"k": k},
                "standard_errors": {"k": k_err},
                "parameter_order": ["k"],
                "covariance": [[None if k_err is None else k_err ** 2]],
                "paper_value": {"k": float(f.get("k_paper", 28.5))},
                "fit": {"method": "generalised least squares, weighted by the seed scatter, the shared c = 0 "
                                  "reference correlated (refsim.analysis.fit_cubic)" if f["weighted"] else
                                  "unweighted least squares, standard error from the residuals "
                                  "(no seed scatter; refsim.analysis.fit_cubic)",
                        "weighted": bool(f["weighted"]), "points": int(f["points"]), "dof": int(f["dof"]),
                        "chi2_dof": _f(f["chi2_dof"]), "abscissa": "placed concentration (c_placed)"},
            },
            "validity": {
                "c_min": 0.0,
                "c_max": max(max(float(r["concentration"]), float(r["c_placed"])) for r in used),
                "rule": "[0, largest fitted c, requested or placed]; refsim.load_correlation refuses c "
                        "outside it (no extrapolation)",
                "f_p_min": _range(r["f_p"] for r in used + ref)[0],
                "f_p_max": _range(r["f_p"] for r in used + ref)[1],
            },
            "reference": {"mu_f": _f(ref[0]["mu_eff"]) if ref else None,
                          "mu_f_std": _f(ref[0]["mu_eff_std"]) if ref else None,
                          "runs": int(ref[0]["runs"]) if ref else 0,
                          "note": "mean and seed scatter of mu_eff (12) at c = 0, the mu_f of mu_s/mu_f"},
            "data": [{"c": float(r["concentration"]), "c_placed": _f(r["c_placed"]), "runs": int(r["runs"]),
                      "mu_rel": _f(r["mu_rel"]), "mu_rel_std": _f(r["mu_rel_std"]),
                      "mu_rel_err": _f(r["mu_rel_err"]), "mu_eff": _f(r["mu_eff"]), "f_p": _f(r["f_p"])}
                     for r in sel],
        })
        rel.append(entry)

    tables: dict = {}
    for f in fits["power_law"]:
        tables.setdefault((f["method"], f["n_particles"]), []).append(f)
    power = []
    for (m, n), fs in tables.items():
        nodes, omitted = [], []
        for f in sorted(fs, key=lambda f: f["concentration"]):
            c = float(f["concentration"])
            if "error" in f or not (_finite(f.get("n")) and _finite(f.get("M")) and f["n"] > 0 and f["M"] > 0):
                omitted.append({"c": c, "reason": f.get("error", "no finite fit")})
                continue
            sel = [r for r in rows if (r["method"], r["n_particles"], r["concentration"]) == (m, n, c) and r["runs"]]
            nodes.append({"c": c, "c_placed": _f(np.mean([r["c_placed"] for r in sel])) if sel else None,
                          "n": float(f["n"]), "n_err": _f(f["n_err"]), "M": float(f["M"]), "M_err": _f(f["M_err"]),
                          "body_forces": int(f["points"]), "weighted": bool(f["weighted"])})
        if omitted:
            notes.append(f"power law {m}, N = {n}: no fit at c = " + ", ".join(f"{o['c']:g}" for o in omitted)
                         + " (left out of the table)")
        if not nodes:
            continue
        keys = [(m, n, g) for g in spec["body_forces"]]
        sel = [r for r in rows if (r["method"], r["n_particles"]) == (m, n) and r["runs"]
               and r["concentration"] in {nd["c"] for nd in nodes}]
        entry = meta(m, n, keys)
        entry.update({
            "body_forces": [None if g is None else float(g) for g in spec["body_forces"]],
            "model": {
                "name": POWER_LAW_MODEL,
                "formula": "ln v_av = C + (1/n) ln f_p, eq. (13); f_p = M (2 + 1/n)^n (w/2)^-(n+1) v_av^n, eq. (11)",
                "note": "n and M of the suspension fitted over the swept body forces at each c "
                        "(refsim.analysis.fit_power_law via refsim.sweep.fit_sweep); M is absolute (reduced "
                        "units), divide by the c = 0 node's M for a relative consistency",
                "interpolation": "piecewise linear in c for n and for ln M between neighbouring nodes; "
                                 "standard errors of the two nodes combined in quadrature with the same "
                                 "weights (independent fits); no extrapolation beyond the first or last node",
                "standard_errors": "n_err, M_err per node (one sigma, delta method)",
            },
            "validity": {"c_min": nodes[0]["c"], "c_max": nodes[-1]["c"],
                         "rule": "[first node, last node] in the swept (requested) c; refused outside",
                         "f_p_min": _range(r["f_p"] for r in sel)[0], "f_p_max": _range(r["f_p"] for r in sel)[1]},
            "nodes": nodes,
            "omitted": omitted,
        })
        power.append(entry)

    if not rel and not power:
        raise SceneError("sweep folder", str(sweep_dir), "a sweep with finished runs at c = 0 and c > 0 "
                         "(nothing to export: no fit could be made)")
    return {"schema": SCHEMA, "schema_version": SCHEMA_VERSION, "refsim_version": __version__,
            "description": DESCRIPTION,
            "source": {"sweep_folder": Path(sweep_dir).name, "sweep_plan": spec},
            "relative_viscosity": rel, "power_law": power}


def to_csv(doc) -> str:
    """The spreadsheet form of an export document: one row per fitted point or table node."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=CSV_COLUMNS, lineterminator="\n")
    w.writeheader()
    fmt = lambda v: "" if v is None else (repr(float(v)) if isinstance(v, float) else v)  # noqa: E731
    head = {"schema": doc["schema"], "schema_version": doc["schema_version"], "refsim_version": doc["refsim_version"]}

    def common(e):
        car = e["carrier"]
        return {**head, "method": e["method"], "n_particles": e["n_particles"], "R_over_a": e["resolution_R_over_a"],
                "carrier": car["type"], "behavior_index": car.get("behavior_index", 1.0),
                "consistency": car.get("consistency"), "c_min": e["validity"]["c_min"],
                "c_max": e["validity"]["c_max"], "f_p_min": e["validity"]["f_p_min"],
                "f_p_max": e["validity"]["f_p_max"]}
    for e in doc["relative_viscosity"]:
        k, k_err = e["model"]["parameters"]["k"], e["model"]["standard_errors"]["k"]
        for p in e["data"]:
            c = p["c_placed"] if p["c_placed"] is not None else p["c"]
            w.writerow({k_: fmt(v) for k_, v in {
                **common(e), "table": "relative_viscosity",
                "body_force": "default" if e["body_force"] is None else e["body_force"],
                "c": p["c"], "c_placed": p["c_placed"], "runs": p["runs"], "mu_rel": p["mu_rel"],
                "mu_rel_std": p["mu_rel_std"], "mu_rel_err": p["mu_rel_err"], "mu_rel_fit": 1 + 2 * c + k * c ** 3,
                "k": k, "k_err": k_err}.items()})
    for e in doc["power_law"]:
        for nd in e["nodes"]:
            w.writerow({k_: fmt(v) for k_, v in {
                **common(e), "table": "power_law", "body_force": "swept", "c": nd["c"], "c_placed": nd["c_placed"],
                "n": nd["n"], "n_err": nd["n_err"], "M": nd["M"], "M_err": nd["M_err"],
                "body_forces": nd["body_forces"]}.items()})
    return buf.getvalue()


def export(sweep_dir, path, fits=None, notes=None, include_unfinished=False) -> tuple[Path, Path]:
    """Write the correlation of the sweep in ``sweep_dir`` to ``path`` (JSON) and ``path`` with suffix
    ``.csv``, each atomically (the CSV first, so a whole JSON means both were written).  Returns both paths."""
    path = check_export_path(path)
    doc = build(sweep_dir, fits=fits, notes=notes, include_unfinished=include_unfinished)
    csv_path = path.with_suffix(".csv")
    atomic_write_bytes(csv_path, to_csv(doc).encode())
    atomic_write_json(path, doc)
    return path, csv_path


# --------------------------------------------------------------------------- loading
