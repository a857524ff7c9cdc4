"""The ``refsim`` command line (the contract docs and outside checks rely on; see DESIGN.md)."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from .scene import SceneError


class UsageError(SceneError):
    pass


class _Parser(argparse.ArgumentParser):
    """argparse that reports a usage error as one line (exit code 2), like every other bad input."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def check_out_folder(out, scene, overwrite: bool = False) -> None:
    """Refuse to mix runs: ``out`` may be new, empty, or hold a result/checkpoint of the same scene."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise SceneError("out", str(out), "a folder (a file of that name exists)")
    if overwrite or not out.exists():
        return
    from .storage import read_json
    res = out / "result.json"
    if res.exists():
        try:
            old = read_json(res).get("scene", {})
        except (OSError, ValueError):
            old = {}
        if old != json.loads(json.dumps(scene.to_dict())):
            raise SceneError("out", str(out), "a folder without another scene's result "
                             "(use --overwrite to replace it, or choose another --out)")
    from .runner import CHECKPOINT, LEGACY_CHECKPOINT
    if (out / CHECKPOINT).exists():
        raise SceneError("out", str(out), "a folder without a stopped run "
                         "(continue it with `refsim run --resume DIR`, or --overwrite)")
    if (out / LEGACY_CHECKPOINT).exists():
        raise SceneError("out", str(out), f"a folder without the {LEGACY_CHECKPOINT} of an older refsim "
                         "(which cannot be resumed: delete it, or --overwrite)")


def _progress_printer(stream=sys.stderr, every: float = 10.0):
    """Progress of a run on stderr: one updating line on a terminal, a line every ``every`` s otherwise."""
    import time
    tty = hasattr(stream, "isatty") and stream.isatty()
    last = [-1e9]

    def show(run):
        now = time.monotonic()
        if not (tty or run.done or now - last[0] >= every):
            return
        last[0] = now
        sim = run.sim
        frac = sim.step_count / max(run.max_steps, 1)
        v = run.com.v[-1] if run.com.v else float("nan")
        rate = sim.state.n * sim.step_count / run.wall_seconds if run.wall_seconds else 0.0
        msg = (f"step {sim.step_count}/{run.max_steps} ({100 * frac:5.1f}%)  t = {sim.time:.4g}  "
               f"v_com = {v:.5g}  {rate / 1e6:.2f} M particle-steps/s")
        if run.done:
            msg += f"  [{run.stopped_because}]"
        if tty:
            print("\r" + msg.ljust(110), end="\n" if run.done else "", file=stream, flush=True)
        else:
            print(msg, file=stream, flush=True)
    return show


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
        "Run one channel scene (section 4) and write DIR/result.json and DIR/arrays.npz. "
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


def cmd_run(a) -> int:
    import refsim
    progress = None if a.quiet else _progress_printer()
    if a.resume:
        res = refsim.resume(a.resume, progress=progress, checkpoint_every=a.checkpoint_every)
        out = a.resume
    else:
        if not a.out:
            raise UsageError("--out", None, "an output folder (refsim run ... --out DIR)")
        fields = {k: getattr(a, k) for k in ("method", "concentration", "n_particles", "seed", "steps", "time",
                                             "until_steady", "rtol", "max_time", "init", "profile_every",
                                             "body_force", "dt", "dt_factor", "start_mu_rel", "carrier",
                                             "behavior_index", "consistency")}
        if a.rtol is not None and a.steps is None and a.time is None:
            from .plan import describe, plan_fields
            plan, fields = plan_fields(a.scene, **fields)
            if plan is not None:
                print(describe(plan), flush=True)
        res = refsim.run(a.scene, out=a.out, progress=progress, checkpoint_every=a.checkpoint_every,
                         overwrite=a.overwrite, **fields)
        out = a.out
    print(f"{res.method}: c = {res.concentration:.4f} ({res.n_proppant} disks), N = {res.n_particles} "
          f"({res.n_total} particles with walls and members), "
          f"{res.steps} steps of dt = {res.dt:.4g} (t = {res.time:.4g}), {res.stopped_because}")
    print(f"v_av   = {res.v_av:.6g} +- {res.v_av_stderr:.2g}  (steady from t = {res.steady_from_time:.4g})")
    print(f"mu_eff = {res.mu_eff:.6g} +- {res.mu_eff_stderr:.2g}  (eq. 12, w = {res.channel_width:.4g}, "
          f"f_p = {res.f_p:.4g})")
    print(f"parabola deviation = {res.parabola_deviation:.3g}, hydrodynamic width = {res.hydrodynamic_width:.4g}")
    print(f"{res.wall_seconds:.1f} s, {res.particle_steps_per_second / 1e6:.2f} M particle-steps/s; "
          f"wrote {Path(out) / 'result.json'}")
    return 0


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
    return p


def main(argv=None) -> int:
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
    except KeyboardInterrupt:
        print("refsim: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # DivergenceError and friends: one clear line, no traceback
        from .simulation import DivergenceError
        if isinstance(exc, DivergenceError):
            print(f"refsim: error: {exc}", file=sys.stderr)
            return 3
        raise


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
