"""``refsim oracle``: mu_rel of a layout of disks by steady Stokes flow (:mod:`refsim.oracle`), the
referee of the particle methods' figure 6."""
from __future__ import annotations

import math
import sys

from ..runner import Progress
from ..scene import SceneError


def add_parser(sub) -> None:
    o = sub.add_parser("oracle", help="mu_rel of a run's disks (or a CSV of centres) in steady Stokes flow",
                       description=(
        "Steady Stokes flow of the channel's disks on a stream-function grid (nothing of the particle "
        "methods), extrapolated in the mesh: mu_rel = mu_eff(c) / mu_eff(0) by the definition (12) "
        "with the mass-weighted v_av. Free disks (rho_p = r rho_f, force- and torque-free) or --fixed "
        "(held at rest, a porous channel). Give a run folder (its t = 0 layout after the method's "
        "equilibration, or --at the time of its checkpoint) or --layout FILE.csv with header x,y."))
    o.add_argument("run_dir", metavar="RUN_DIR", nargs="?", help="a refsim run folder")
    o.add_argument("--at", type=float, metavar="T", help="the layout at time T: 0 (default) or the checkpoint's")
    o.add_argument("--layout", metavar="FILE.csv", help="disk centres, header x,y (instead of RUN_DIR)")
    o.add_argument("--width", type=float, metavar="W", help="channel width w (walls at y = 0 and y = w)")
    o.add_argument("--length", type=float, metavar="L", help="periodic channel length L (default: w)")
    o.add_argument("--radius", type=float, metavar="R", help="disk radius R")
    o.add_argument("--density-ratio", type=float, dest="density_ratio", metavar="r",
                   help="rho_p / rho_f (30); default 2 (the paper's), or the run's")
    o.add_argument("--fixed", action="store_true", help="hold the disks at rest (a porous channel)")
    o.add_argument("--levels", metavar="K,K,K", help="mesh levels in cells per disk radius (default 12,16,20,24,32,40; "
                   "at least three)")
    o.add_argument("--bracket", action="store_true", help="also the arithmetic averaging on the finest grid, "
                   "an upper bound (one more solve)")
    o.add_argument("--bond-gap", type=float, dest="bond_gap", metavar="G",
                   help="experiment: disks whose surfaces are closer than G move as one rigid body")
    o.add_argument("--radius-offset", type=float, dest="radius_offset", metavar="DELTA", default=0.0,
                   help="experiment: hydrodynamic radius R + DELTA (mass still that of R; grown disks that overlap "
                        "move as one body)")
    o.add_argument("--json", metavar="OUT.json", dest="json_out", help="write the result (mu_rel, error, the "
                   "levels, the flux, the layout, each disk's U and Omega)")
    o.add_argument("--fields", action="store_true", help="with --json: also the finest grid's velocity field "
                   "(u on the u-faces, v on the inner v-faces; tens of MB)")
    o.add_argument("--quiet", action="store_true", help="no progress lines")
    o.set_defaults(func=cmd_oracle)


def _levels(text):
    if text is None:
        return None
    try:
        ks = [float(t) for t in text.split(",") if t.strip()]
    except ValueError:
        raise SceneError("levels", text, "comma-separated numbers of cells per radius, e.g. 8,12,16") from None
    if len(ks) < 3 or not all(math.isfinite(k) and 0 < k <= 64 for k in ks) or len(set(ks)) != len(ks):
        raise SceneError("levels", text, "at least three different numbers in (0, 64]")
    return ks


def cmd_oracle(a) -> int:
    from .. import oracle
    from ..storage import atomic_write_json, writable_file
    levels = _levels(a.levels)
    out = writable_file(a.json_out, "json") if a.json_out else None      # a bad target before any work
    if (a.run_dir is None) == (a.layout is None):
        raise SceneError("layout", a.layout, "either RUN_DIR or --layout FILE.csv, not both")
    if a.layout is not None:
        if a.at is not None:
            raise SceneError("at", a.at, "--at with RUN_DIR only")
        for name in ("width", "radius"):
            if getattr(a, name) is None:
                raise SceneError(name, None, f"--{name} with --layout")
        lay = oracle.read_layout_csv(a.layout, width=a.width, length=a.width if a.length is None else a.length,
                                     radius=a.radius, density_ratio=2.0 if a.density_ratio is None else a.density_ratio)
    else:
        for name in ("width", "length", "radius"):
            if getattr(a, name) is not None:
                raise SceneError(name, getattr(a, name), f"--{name} with --layout only (a run has its own)")
        lay = oracle.layout_from_run(a.run_dir, at=a.at)
        if a.density_ratio is not None:
            from dataclasses import replace
            lay = replace(lay, density_ratio=a.density_ratio)
        if lay.note:
            print(f"note: {lay.note}", file=sys.stderr)
        n_over = len(lay.centres) - int(oracle.clusters(lay).max()) - 1 if len(lay.centres) else 0
        if n_over:
            print(f"note: the run's disks overlap in {n_over} place(s) (a particle method's disks can press into "
                  "each other): each group of overlapping disks moves as one rigid body", file=sys.stderr)
    levels = levels or oracle.LEVELS
    g = oracle.grid_for(lay, max(levels))
    if g.unknowns > oracle.MAX_UNKNOWNS:
        raise SceneError("levels", max(levels), f"a finest grid of at most {oracle.MAX_UNKNOWNS} unknowns "
                         f"({g.nx} x {g.ny} cells has {g.unknowns}): fewer cells per radius")
    mode = "fixed disks" if a.fixed else f"free disks, rho_p/rho_f = {lay.density_ratio:g}"
    print(f"oracle: {len(lay.centres)} disks of R = {lay.radius:.6g} "
          f"in {lay.length:.6g} x {lay.width:.6g} (c = {lay.concentration:.4f}), {mode}; "
          f"levels R/h = {', '.join(f'{k:g}' for k in levels)}", file=sys.stderr if a.quiet else sys.stdout)

    printer = Progress("solve", len(levels) + bool(a.bracket and not a.fixed), quiet=a.quiet, unit="solves")

    def progress(k, n, text):
        printer.event(k, text)

    oracle.clusters(lay, a.bond_gap, a.radius_offset)       # bad experiment options: refused before any solve
    res = oracle.mu_rel(lay, levels=levels, fixed=a.fixed, bracket=a.bracket, progress=progress,
                        bond_gap=a.bond_gap, radius_offset=a.radius_offset)
    print(f"mu_rel = {res.mu_rel:.4f} +- {res.error:.4f} ({100 * res.error / res.mu_rel:.2f} %: extrapolated in h "
          f"from the finest level's {res.levels[-1]['mu_rel']:.4f}, a lower bound; fit scatter {res.scatter:.1e})")
    if math.isfinite(res.upper):
        print(f"upper bound (arithmetic averaging, finest grid): {res.upper:.5f}")
    for r in res.levels:
        print(f"  R/h = {r['cells_per_radius']:>4g}  grid {r['nx']} x {r['ny']}  mu_rel {r['mu_rel']:.6f}")
    print(f"cost: {res.cpu_seconds:.1f} CPU-s, peak memory {res.peak_rss_mb:.0f} MB")
    if out is not None:
        atomic_write_json(out, res.to_dict(fields=a.fields))
        print(f"wrote {out}")
    return 0
