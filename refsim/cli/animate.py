"""``refsim animate``: a video of a run that kept frames (``refsim run ... --snapshots-every K``)."""
from __future__ import annotations

from .common import _say


def add_parser(sub) -> None:
    p = sub.add_parser("animate", help="a video of a run: the disks over the fluid velocity field",
                       description=(
                           "Draw the frames a run kept (refsim run ... --snapshots-every K) into a video: the "
                           "fluid velocity field, the disks coloured by angular velocity with an orientation "
                           "mark, the time and mu_eff/mu_f of the instant in the title. MP4 through ffmpeg "
                           "(pip install 'refsim[video]' brings one), else an animated GIF."))
    p.add_argument("folder", metavar="RUN_DIR", help="a finished run folder with frames.npz")
    p.add_argument("--out", help="the video file, .mp4 or .gif (default RUN_DIR/animation.mp4, or .gif "
                                 "without ffmpeg)")
    p.add_argument("--frames", type=int, dest="n_frames", help="draw this many frames, evenly spaced (default all)")
    p.add_argument("--fps", type=float, default=10.0, help="frames per second of the video (default 10)")
    p.add_argument("--field", default="speed", help="the fluid field: speed, ux or vorticity (default speed)")
    p.add_argument("--still", metavar="PNG", help="write one frame as a PNG instead (the last, or --at)")
    p.add_argument("--at", type=float, help="with --still: the frame nearest this time")
    p.set_defaults(func=cmd_animate)


def cmd_animate(a) -> int:
    from .. import animate
    from ..scene import SceneError
    if a.at is not None and not a.still:
        raise SceneError("--at", a.at, "with --still PNG (a video draws every frame)")
    if a.still:
        path = animate.still(a.folder, a.still, at=a.at, field=a.field)
        _say(f"wrote {path}")
        return 0
    path, writer = animate.animate(a.folder, a.out, n_frames=a.n_frames, fps=a.fps, field=a.field)
    _say(f"wrote {path} ({'MP4 through ffmpeg' if writer == 'ffmpeg' else 'animated GIF through Pillow: no ffmpeg found'})")
    return 0
