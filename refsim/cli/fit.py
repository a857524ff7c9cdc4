"""``refsim fit``: the cubic (34) and the power law (13) fitted to a sweep, and the correlation export."""
from __future__ import annotations

import sys

from ..sweep import fit_sweep


def add_parser(sub) -> None:
    f = sub.add_parser("fit", help="fit 1 + 2c + k c^3 (and n, M of (13)) to a sweep", description=(
        "Weighted least-squares fit of mu_s(c)/mu_s(0) = 1 + 2c + k c^3 per method (eq. 34 has k = 28.5); "
        "where body forces were swept, n and M of eq. (13) per (method, c). --export FILE.json also writes "
        "the fits as a versioned correlation (schema refsim.viscosity-correlation) and FILE.csv beside it; "
        "load it with refsim.load_correlation."))
    f.add_argument("sweep_dir", metavar="SWEEP_DIR")
    f.add_argument("--export", metavar="FILE.json", help="write the fitted correlation (JSON, plus FILE.csv) "
                   "for other codes; the folder must exist")
    f.set_defaults(func=cmd_fit)


def cmd_fit(a) -> int:
    export = getattr(a, "export", None)
    if export is not None:  # a bad target is refused before any fit
        from ..export import check_export_path
        check_export_path(export)
    res = fit_sweep(a.sweep_dir)
    print("mu_s(c)/mu_s(0) = 1 + 2c + k c^3 (eq. 34 of the paper: k = 28.5), at the placed concentrations")
    for f in res["cubic"]:
        g = "" if f["body_force"] is None else f", g = {f['body_force']:g}"
        how = ("weighted by the seed scatter, c = 0 reference correlated" if f["weighted"]
               else "unweighted (no seed scatter), error from the residuals")
        print(f"  {f['method']} (N = {f['n_particles']}{g}): k = {f['k']:.4g} +- {f['k_err']:.2g}, "
              f"chi2/dof = {f['chi2_dof']:.3g} ({f['dof']} dof, {f['points']} points; {how})")
    if res["power_law"]:
        print("power law (13): ln v_av = C + (1/n) ln f_p, n and M per (method, c)")
        for f in res["power_law"]:
            head = f"  {f['method']} (N = {f['n_particles']}) c = {f['concentration']:g}:"
            if "error" in f:
                print(f"{head} no fit ({f['error']})")
            else:
                print(f"{head} n = {f['n']:.4g} +- {f['n_err']:.2g}, M = {f['M']:.4g} +- {f['M_err']:.2g} "
                      f"({f['points']} body forces, {'weighted' if f['weighted'] else 'unweighted'})")
    if export is not None:
        from ..export import export as write_correlation
        notes: list = []
        json_path, csv_path = write_correlation(a.sweep_dir, export, fits=res, notes=notes)
        for n in notes:
            print(f"note: {n}", file=sys.stderr)
        print(f"wrote {json_path} and {csv_path} (load with refsim.load_correlation)")
    return 0
