"""The ``refsim`` command line (the contract docs and outside checks rely on; see DESIGN.md)."""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from .scene import SceneError
from .storage import check_out_folder  # noqa: F401  (the folder rule lives in storage)


class UsageError(SceneError):
    pass


class _Parser(argparse.ArgumentParser):
    """argparse that reports a usage error as one line (exit code 2), like every other bad input."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _progress_printer(stream=None, every: float = 10.0, tty=None):
    """Progress of a run (:meth:`refsim.runner.Run.progress_text`: what the stopping rule waits for and
    an ETA): one updating line on a terminal, a line every ``every`` s otherwise, and the last line
    when the run ends.  A stream that breaks (``2>&1 | head``) silences it; the run goes on."""
    import shutil
    import time
    stream = sys.stderr if stream is None else stream
    tty = (hasattr(stream, "isatty") and stream.isatty()) if tty is None else tty
    last = [-1e9]
    broken = [False]

    def show(run):
        now = time.monotonic()
        if broken[0] or not (tty or run.done or now - last[0] >= every):
            return
        last[0] = now
        msg = run.progress_text()
        try:
            if tty and not run.done:
                cols = max(shutil.get_terminal_size((120, 24)).columns - 1, 40)
                print("\r" + msg[:cols].ljust(cols), end="", file=stream, flush=True)
            else:
                print(("\r" if tty else "") + msg, file=stream, flush=True)
        except (BrokenPipeError, ValueError):  # a closed pipe or stream: stop reporting, keep running
            broken[0] = True
    return show


def _quiet_stdout() -> None:
    """Point stdout at /dev/null after its reader went away (``refsim ... | head``), so that later
    writes and the flush at exit do not raise BrokenPipeError again."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError, AttributeError):
        pass


def _say(text: str = "") -> None:
    """Print a line of results; a closed stdout (``| head``) drops it and the work goes on."""
    try:
        print(text, flush=True)
    except BrokenPipeError:
        _quiet_stdout()


def add_run_length_arguments(p, what: str = "the run") -> None:
    """The run-length and start options shared by ``refsim run`` and ``refsim sweep``."""
    from .scene import INITS
    g = p.add_mutually_exclusive_group()
    g.add_argument("--steps", type=int, help=f"number of time steps of {what}")
    g.add_argument("--time", type=float, help=f"simulated time of {what}")
    g.add_argument("--until-steady", action="store_true", default=None, dest="until_steady",
                   help=f"stop {what} at steady state with relative standard error --rtol (the default)")
    p.add_argument("--rtol", type=float, help="asked relative standard error of v_av (default 0.03); "
                   "`refsim run --rtol R` also plans N, dt and the window from it")
    p.add_argument("--max-time", type=float, dest="max_time", help=f"cap on simulated time of {what}")
    p.add_argument("--init", choices=list(INITS), help="start profile")
    p.add_argument("--start-mu-rel", type=float, dest="start_mu_rel", metavar="MU_REL",
                   help="with --init suspension: start from the Poiseuille profile of this mu_s/mu_f "
                        "(e.g. measured at a coarser N) instead of fit (34)")
    p.add_argument("--dt-factor", type=float, dest="dt_factor", help="time step as a fraction of t*")
    from .scene import CARRIERS
    p.add_argument("--carrier", choices=list(CARRIERS), help="carrier rheology (8) (default newtonian)")
    p.add_argument("--behavior-index", type=float, dest="behavior_index", metavar="N",
                   help="behaviour index n of a power-law carrier (8)")
    p.add_argument("--consistency", type=float, metavar="M",
                   help="consistency M of a power-law carrier (8) (default: the wall viscosity of the Newtonian one)")


def _add_run(sub):
    p = sub.add_parser("run", help="run one channel scene", description=(
        "Run one channel scene (section 4) and write DIR/result.json, DIR/arrays.npz and the picture "
        "DIR/run.png (profile against (9), v(t) with the steady window, the disks). "
        "Without --steps/--time the run stops at steady state once v_av is known to --rtol. "
        "Given --rtol R (and no --steps/--time), the run is planned first: N (unless --particles), the time "
        "step and the averaging window are chosen from the measured work-precision data and the scaling "
        "laws (21)-(28) so that mu_eff reaches relative standard error R at the least cost, and the plan "
        "is printed; an R out of reach is refused before any work."))
    p.add_argument("scene", nargs="?", help="scene TOML file (fields as in refsim.Scene); flags override it")
    p.add_argument("--method", help="method name (see `refsim methods`); default pd")
    p.add_argument("--concentration", type=float, help="proppant area fraction c of eq. (29), 0..0.5")
    p.add_argument("--particles", type=int, dest="n_particles", help="number of lattice sites N")
    p.add_argument("--seed", type=int, help="random seed (proppant placement, thermal velocities)")
    add_run_length_arguments(p)
    p.add_argument("--profile-every", type=int, dest="profile_every", help="keep a profile snapshot every K steps")
    p.add_argument("--body-force", type=float, dest="body_force", help="body force g per unit mass")
    p.add_argument("--dt", type=float, help="time step (default: from the stability limits)")
    p.add_argument("--out", help="output folder")
    p.add_argument("--resume", metavar="DIR", help="continue the stopped run in DIR")
    p.add_argument("--overwrite", action="store_true", help="replace another scene's result in --out")
    p.add_argument("--checkpoint-every", type=int, dest="checkpoint_every", help="checkpoint every K steps")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.add_argument("--no-plot", action="store_true", dest="no_plot", help="do not draw DIR/run.png")


#: the scene fields `refsim run` takes as flags
RUN_SCENE_FLAGS = ("method", "concentration", "n_particles", "seed", "steps", "time", "until_steady", "rtol",
                   "max_time", "init", "profile_every", "body_force", "dt", "dt_factor", "start_mu_rel", "carrier",
                   "behavior_index", "consistency")


def cmd_run(a) -> int:
    import refsim
    progress = None if a.quiet else _progress_printer()
    if a.resume:
        extra = [f"--{k.replace('_', '-')}" for k in RUN_SCENE_FLAGS if getattr(a, k, None) is not None]
        extra += ["a scene file"] * bool(a.scene) + ["--out"] * bool(a.out) + ["--overwrite"] * bool(a.overwrite)
        if extra:   # the checkpoint holds the scene: these would be silently ignored
            raise UsageError("--resume", a.resume, f"alone with --checkpoint-every/--quiet/--no-plot (the stopped "
                             f"run keeps its own scene and folder; not {', '.join(extra)})")
        res = refsim.resume(a.resume, progress=progress, checkpoint_every=a.checkpoint_every)
        out = a.resume
    else:
        if not a.out:
            raise UsageError("--out", None, "an output folder (refsim run ... --out DIR)")
        fields = {k: getattr(a, k) for k in RUN_SCENE_FLAGS}
        if a.rtol is not None and a.steps is None and a.time is None:
            from .plan import describe, plan_fields
            plan, fields = plan_fields(a.scene, **fields)
            if plan is not None:
                _say(describe(plan))
        res = refsim.run(a.scene, out=a.out, progress=progress, checkpoint_every=a.checkpoint_every,
                         overwrite=a.overwrite, **fields)
        out = a.out
    wrote = [Path(out) / "result.json"]
    if not a.no_plot:
        png = draw_run(res, Path(out))
        wrote += [png] if png is not None else []
    _say(f"{res.method}: c = {res.concentration:.4f} ({res.n_proppant} disks), N = {res.n_particles} "
         f"({res.n_total} particles with walls and members), "
         f"{res.steps} steps of dt = {res.dt:.4g} (t = {res.time:.4g}), {res.stopped_because}")
    _say(f"v_av   = {res.v_av:.6g} +- {res.v_av_stderr:.2g}  (steady from t = {res.steady_from_time:.4g})")
    _say(f"mu_eff = {res.mu_eff:.6g} +- {res.mu_eff_stderr:.2g}  (eq. 12, w = {res.channel_width:.4g}, "
         f"f_p = {res.f_p:.4g})")
    _say(f"parabola deviation = {res.parabola_deviation:.3g}, hydrodynamic width = {res.hydrodynamic_width:.4g}")
    _say(f"{res.wall_seconds:.1f} s, {res.particle_steps_per_second / 1e6:.2f} M particle-steps/s; "
         f"wrote {', '.join(str(p) for p in wrote)}")
    return 0


RUN_PNG = "run.png"


def draw_run(res, folder: Path):
    """Draw ``folder/run.png`` (:func:`refsim.plots.run_summary`); return its path, or None with a
    warning on stderr if it cannot be drawn (the result itself is saved before and kept)."""
    try:
        from . import plots
        path = Path(folder) / RUN_PNG
        plots.run_summary(res, path)
        return path
    except Exception as exc:  # noqa: BLE001 - a picture is never worth a result
        try:
            print(f"refsim: warning: could not draw {Path(folder) / RUN_PNG} ({type(exc).__name__}: {exc}); "
                  f"the result is saved", file=sys.stderr, flush=True)
        except (BrokenPipeError, ValueError):
            pass
        return None


def _add_plot(sub):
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
    from .result import Result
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
    from . import plots
    from .result import Result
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
            label = f"{method}, N = {n}" + (f", g = {g}" if g and g != "default" else "")
            series.append((label, [num(r["concentration"]) for r in rs], [num(r["mu_rel"]) for r in rs],
                           plots.nan_to_zero([num(r["mu_rel_std"]) for r in rs]), "osd^v"[k % 5],
                           plots.COLORS.get(method, f"C{k}")))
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


def cmd_methods(a) -> int:
    from .plugins import methods
    table = methods()
    width = max((len(k) for k in table), default=4)
    for name, (cls, plugin) in sorted(table.items()):
        src = f"plugin {plugin} ({cls.__module__.split('.')[0]})"
        print(f"{name:<{width}}  {src:<34} {getattr(cls, 'description', '')}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    from . import __version__
    p = _Parser(prog="refsim", description=(
        "Particle dynamics and SPH of a proppant suspension in a narrow channel "
        "(reference implementation)."))
    p.add_argument("--version", action="version", version=f"refsim {__version__}")
    sub = p.add_subparsers(dest="command", required=True)
    m = sub.add_parser("methods", help="list installed methods and their plugins")
    m.set_defaults(func=cmd_methods)
    _add_run(sub)
    sub.choices["run"].set_defaults(func=cmd_run)
    for mod in ("sweep", "reproduce", "bench"):
        try:
            module = __import__(f"refsim.{mod}", fromlist=["add_parser"])
        except ImportError:
            continue
        module.add_parser(sub)
    _add_plot(sub)
    return p


def main(argv=None) -> int:
    try:
        return _main(argv)
    except BrokenPipeError:  # the reader of stdout went away (`refsim ... | head`): stop quietly
        _quiet_stdout()
        return 141           # 128 + SIGPIPE, what a shell reports for a command killed by the pipe


def _main(argv=None) -> int:
    parser = build_parser()
    try:
        a = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version, usage errors
        return int(exc.code or 0)
    try:
        return int(a.func(a) or 0)
    except SceneError as exc:
        print(f"refsim: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:
        from .runner import RunInterrupted
        print(f"refsim: interrupted: {exc}" if isinstance(exc, RunInterrupted) else "refsim: interrupted",
              file=sys.stderr)
        return 130
    except BrokenPipeError:
        raise
    except Exception as exc:  # DivergenceError and friends: one clear line, no traceback
        from .runner import MethodContractError
        from .simulation import DivergenceError
        if isinstance(exc, DivergenceError):
            print(f"refsim: error: {exc}", file=sys.stderr)
            return 3
        if isinstance(exc, MethodContractError):
            print(f"refsim: error: {exc}", file=sys.stderr)
            return 1
        raise


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
