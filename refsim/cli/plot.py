"""``refsim plot``: the picture of a run folder, or of every run and mu_rel of a sweep folder."""
from __future__ import annotations

import sys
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
                           "sweep folder (holding sweep.json): DIR/relative_viscosity.png from its runs (the "
                           "summary recomputed, never a summary.csv as found) and run.png in every finished "
                           "run folder."))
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
        from ..sweep import kind_problem, physical_problem
        kind = kind_problem(res)
        if kind is not None:
            raise SceneError("result", str(folder / "result.json"), f"a result of refsim run ({kind})")
        problem = physical_problem(res)
        if problem is not None:     # drawn as found, but said: a sweep's fit would leave it out
            print(f"note: {folder / 'result.json'} is not a physical run ({problem}); drawn as found, "
                  f"left out of a sweep's fit", file=sys.stderr)
        png = draw_run(res, folder)
        if png is None:
            return 1
        _say(f"wrote {png}")
        return 0
    if (folder / "sweep.json").is_file():
        return _plot_sweep(folder, a.summary_only)
    raise SceneError("DIR", str(folder), "a run folder (holding result.json) or a sweep folder (holding sweep.json)")


def _plot_sweep(folder: Path, summary_only: bool) -> int:
    """relative_viscosity.png from the runs of the sweep (the summary recomputed from them, as the sweep
    writes it; a summary.csv found there is not read), and run.png in each finished run's folder.  A
    ``runs`` that is a symbolic link is refused; a run folder that is one is left out (a note), never drawn
    into."""
    from .. import plots
    from .. import sweep as sw
    from ..summary import summary_rows
    spec = sw.read_sweep(folder)
    dropped: list = []
    items = sw.results(folder, spec, dropped)
    for n in sw.dropped_notes(dropped):
        _say(f"note: {n}")
    failed = 0
    rows = [r for r in summary_rows(items, with_body_force=True) if r["runs"]]
    if rows:
        groups: dict = {}
        for r in rows:
            groups.setdefault((r["method"], r["n_particles"], r["body_force"]), []).append(r)
        multi = len(spec["body_forces"]) > 1
        series = []
        for k, ((method, n, g), rs) in enumerate(sorted(groups.items(), key=lambda kv: repr(kv[0]))):
            rs = sorted(rs, key=lambda r: r["concentration"])
            label = f"{registry.label(method)}, N = {n}" + (f", g = {g:g}" if multi and g is not None else "")
            series.append((label, [r["concentration"] for r in rs], [r["mu_rel"] for r in rs],
                           plots.nan_to_zero([r["mu_rel_std"] for r in rs]), "osd^v"[k % 5],
                           registry.color(method, k)))
        path = folder / "relative_viscosity.png"
        plots.relative_viscosity([("relative viscosity", series)], path,
                                 caption=f"{folder}: mean ± std over seeds (from the runs)")
        _say(f"wrote {path}")
    else:
        _say(f"no finished runs in {folder / sw.RUNS_DIR} yet: no relative_viscosity.png")
    if not summary_only:
        n = 0
        for kw, res in items:
            if res is None:
                continue
            run = folder / sw.RUNS_DIR / sw.run_key(kw["method"], kw["concentration"], kw["n_particles"],
                                                   kw["body_force"], kw["seed"])    # never a link: results()
            if draw_run(res, run) is None:
                failed += 1
            else:
                n += 1
        _say(f"wrote {RUN_PNG} in {n} run folder(s) of {folder / sw.RUNS_DIR}" + (f"; {failed} failed" if failed else ""))
    return 1 if failed else 0
