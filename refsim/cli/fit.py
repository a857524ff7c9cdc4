"""``refsim fit``: the cubic (34) and the power law (13) fitted to a sweep, and the correlation export."""
from __future__ import annotations

import sys

from .. import registry
from ..scene import SceneError
from ..summary import range_text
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
    f.add_argument("--include-unfinished", action="store_true", dest="include_unfinished",
                   help="keep runs that reached their time cap in the means the cubic is fitted to (default: "
                        "left out and counted)")
    f.add_argument("--power-law", action="store_true", dest="power_law",
                   help="the rheology: n(c) and M(c) of (13) fitted seed by seed over the swept body forces, "
                        "with their 95%% intervals over seeds and the Peclet and Reynolds numbers of the points")
    f.set_defaults(func=cmd_fit)


def cmd_fit(a) -> int:
    export = getattr(a, "export", None)
    if export is not None:  # a bad target is refused before any fit
        from ..export import check_export_path
        check_export_path(export)
    res = fit_sweep(a.sweep_dir, include_unfinished=a.include_unfinished)
    from ..sweep import dropped_notes
    for n in dropped_notes(res.get("dropped", [])):
        print(f"note: {n}", file=sys.stderr)
    if getattr(a, "power_law", False):
        return _print_rheology(a.sweep_dir, res)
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
        json_path, csv_path = write_correlation(a.sweep_dir, export, fits=res, notes=notes,
                                                include_unfinished=a.include_unfinished)
        for n in notes:
            print(f"note: {n}", file=sys.stderr)
        print(f"wrote {json_path} and {csv_path} (load with refsim.load_correlation)")
    return 0


def _print_rheology(sweep_dir, res) -> int:
    """The table of ``refsim fit --power-law``."""
    entries = [f for f in res["power_law"] if f.get("seeds")]
    if not res["power_law"]:
        raise SceneError("--power-law", str(sweep_dir), "a sweep over at least two body forces "
                         "(refsim sweep ... --body-forces G1,G2,G3)")
    print("rheology (13): ln v_av = C + (1/n) ln f_p fitted seed by seed over the body forces (one disk "
          "arrangement per seed); mean and 95 % interval over seeds (M: geometric)")
    print(f"  {'method':<8}{'N':>7}{'c':>6}{'seeds':>6}{'n':>9}  {'n interval':<18}{'M':>10}  {'M interval':<22}"
          f"{'Pe (wall)':<20}{'Re (bulk)':<16}")
    for f in entries:
        pe, re_ = f.get("peclet_range"), f.get("reynolds_range")
        pe_txt, re_txt = range_text(pe, athermal=True), range_text(re_)
        print(f"  {registry.label(f['method']):<8}{f['n_particles']:>7}{f['concentration']:>6.3g}{f['seeds']:>6}"
              f"{f['n_seeds']:>9.4f}  [{f['n_lo']:.3f}, {f['n_hi']:.3f}]{'':<3}{f['M_seeds']:>10.4g}  "
              f"[{f['M_lo']:.4g}, {f['M_hi']:.4g}]{'':<4}{pe_txt:<20}{re_txt:<16}")
    for f in res["power_law"]:
        if not f.get("seeds"):
            print(f"  {registry.label(f['method'])} (N = {f['n_particles']}) c = {f['concentration']:g}: no per-seed "
                  f"fit ({f.get('error', 'fewer than two body forces finished for every seed')})")
    print("n = 1: Newtonian; n < 1 shear-thinning, n > 1 shear-thickening.  One seed gives no interval.")
    return 0
