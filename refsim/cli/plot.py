"""``refsim plot``: the picture of a run folder, or of every run and mu_rel of a sweep folder."""
from __future__ import annotations

from pathlib import Path

from .. import registry
from ..scene import SceneError
from .common import _say
from .run import RUN_PNG, draw_run


def add_parser(sub) -> None:
    p = sub.add_parser("plot", help="draw the PNG of a run folder, or of every run and mu_rel of a sweep folder",
                       description=(
                           "Draw the picture of a finished run: DIR/run.png (the profile against the "
                           "parabola (9) and its residual, v(t) with the steady window, the disks). For a "
                           "sweep folder (holding sweep.json): DIR/relative_viscosity.png from summary.csv "
                           "and run.png in every finished run folder."))
    p.add_argument("folder", metavar="DIR", help="a run folder (result.json) or a sweep folder (sweep.json)")
    p.add_argument("--summary-only", action="store_true", dest="summary_only",
                   help="sweep folder: only relative_viscosity.png, no run.png per run")
    p.set_defaults(func=cmd_plot)


def cmd_plot(a) -> int:
    from ..result import Result
    folder = Path(a.folder)
    if (folder / "result.json").is_file():
        try:
            res = Result.load(folder)
        except (OSError, ValueError, TypeError) as exc:
            raise SceneError("DIR", str(folder), f"a folder with a readable result.json ({exc})") from None
        png = draw_run(res, folder)
        if png is None:
            return 1
        _say(f"wrote {png}")
        return 0
    if (folder / "sweep.json").is_file():
        return _plot_sweep(folder, a.summary_only)
    raise SceneError("DIR", str(folder), "a run folder (holding result.json) or a sweep folder (holding sweep.json)")


def _plot_sweep(folder: Path, summary_only: bool) -> int:
    import csv
    import math
    from .. import plots
    from ..result import Result
    failed = 0
    summary = folder / "summary.csv"
    if summary.is_file():
        with open(summary, newline="") as fh:
            rows = list(csv.DictReader(fh))
        groups: dict = {}
        for r in rows:
            key = (r["method"], r["n_particles"], r.get("body_force", ""))
            groups.setdefault(key, []).append(r)

        def num(x):
            try:
                return float(x)
            except (TypeError, ValueError):
                return math.nan
        series = []
        for k, ((method, n, g), rs) in enumerate(sorted(groups.items())):
            rs = sorted(rs, key=lambda r: num(r["concentration"]))
            label = f"{registry.label(method)}, N = {n}" + (f", g = {g}" if g and g != "default" else "")
            series.append((label, [num(r["concentration"]) for r in rs], [num(r["mu_rel"]) for r in rs],
                           plots.nan_to_zero([num(r["mu_rel_std"]) for r in rs]), "osd^v"[k % 5],
                           registry.color(method, k)))
        path = folder / "relative_viscosity.png"
        plots.relative_viscosity([("relative viscosity", series)], path,
                                 caption=f"{folder}: mean ± std over seeds (summary.csv)")
        _say(f"wrote {path}")
    else:
        _say(f"{summary} not found (no finished sweep yet): no relative_viscosity.png")
    if not summary_only:
        runs = sorted(p.parent for p in (folder / "runs").glob("*/result.json"))
        n = 0
        for run in runs:
            try:
                res = Result.load(run)
            except (OSError, ValueError, TypeError):
                failed += 1
                continue
            if draw_run(res, run) is None:
                failed += 1
            else:
                n += 1
        _say(f"wrote {RUN_PNG} in {n} run folder(s) of {folder / 'runs'}" + (f"; {failed} failed" if failed else ""))
    return 1 if failed else 0


