"""``refsim run``: one channel scene, planned from --rtol if asked, with its picture run.png."""
from __future__ import annotations

import sys
from pathlib import Path

from .. import api
from .common import UsageError, _progress_printer, _say, add_run_length_arguments


def add_parser(sub) -> None:
    p = sub.add_parser("run", help="run one channel scene", description=(
        "Run one channel scene (section 4) and write DIR/result.json, DIR/arrays.npz and the picture "
        "DIR/run.png (profile against (9), v(t) with the steady window, the disks). "
        "Without --steps/--time the run stops at steady state once v_av is known to --rtol. "
        "Given --rtol R (and no --steps/--time), the run is planned first: N (unless --particles), the time "
        "step and the averaging window are chosen from the measured work-precision data and the scaling "
        "laws (21)-(28) so that mu_eff reaches relative standard error R at the least cost, and the plan "
        "is printed; an R out of reach is refused before any work."))
    p.add_argument("scene", nargs="?", help="scene TOML file (fields as in refsim.Scene); flags override it")
    p.add_argument("--method", help="method name (see `refsim methods`); default: the one its plugin declares "
                   "the default (the built-ins: pd)")
    p.add_argument("--concentration", type=float, help="proppant area fraction c of eq. (29), 0..0.5")
    p.add_argument("--particles", type=int, dest="n_particles", help="number of lattice sites N")
    p.add_argument("--seed", type=int, help="random seed (proppant placement, thermal velocities)")
    add_run_length_arguments(p)
    p.add_argument("--profile-every", type=int, dest="profile_every", help="keep a profile snapshot every K steps")
    p.add_argument("--snapshots-every", type=int, dest="snapshots_every",
                   help="keep a frame for `refsim animate` every K steps (DIR/frames.npz, float32, capped)")
    p.add_argument("--body-force", type=float, dest="body_force", help="body force g per unit mass")
    p.add_argument("--dt", type=float, help="time step (default: from the stability limits)")
    p.add_argument("--out", help="output folder")
    p.add_argument("--resume", metavar="DIR", help="continue the stopped run in DIR")
    p.add_argument("--overwrite", action="store_true", help="replace another scene's result in --out")
    p.add_argument("--checkpoint-every", type=int, dest="checkpoint_every", help="checkpoint every K steps")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.add_argument("--no-plot", action="store_true", dest="no_plot", help="do not draw DIR/run.png")
    p.set_defaults(func=cmd_run)


#: the scene fields `refsim run` takes as flags
RUN_SCENE_FLAGS = ("method", "concentration", "n_particles", "seed", "steps", "time", "until_steady", "rtol",
                   "max_time", "init", "profile_every", "snapshots_every", "body_force", "dt", "dt_factor", "start_mu_rel", "carrier",
                   "behavior_index", "consistency", "transient", "kernel")


def cmd_run(a) -> int:
    progress = None if a.quiet else _progress_printer()
    if a.resume:
        extra = [f"--{k.replace('_', '-')}" for k in RUN_SCENE_FLAGS if getattr(a, k, None) is not None]
        extra += ["a scene file"] * bool(a.scene) + ["--out"] * bool(a.out) + ["--overwrite"] * bool(a.overwrite)
        if extra:   # the checkpoint holds the scene: these would be silently ignored
            raise UsageError("--resume", a.resume, f"alone with --checkpoint-every/--quiet/--no-plot (the stopped "
                             f"run keeps its own scene and folder; not {', '.join(extra)})")
        res = api.resume(a.resume, progress=progress, checkpoint_every=a.checkpoint_every)
        out = a.resume
    else:
        if not a.out:
            raise UsageError("--out", None, "an output folder (refsim run ... --out DIR)")
        fields = {k: getattr(a, k) for k in RUN_SCENE_FLAGS}
        if a.rtol is not None and a.steps is None and a.time is None:
            from ..plan import describe
            plan, fields = api.plan(a.scene, **fields)
            if plan is not None:
                _say(describe(plan))
        res = api.run(a.scene, out=a.out, progress=progress, checkpoint_every=a.checkpoint_every,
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
        from .. import plots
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


