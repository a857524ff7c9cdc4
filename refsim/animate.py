"""Watch a run: the disks tumbling through the channel over the fluid's velocity field.

A run keeps frames when asked (``Scene.snapshots_every``, :class:`refsim.observers.Frames`, written
as ``DIR/frames.npz``); :func:`animate` draws them into a video and :func:`still` one of them into a
PNG.  Each frame shows the fluid velocity on the frame grid (``speed`` |v|, ``ux`` the velocity
along the flow, or ``vorticity`` dv/dx - du/dy), the disks coloured by their angular velocity with a
mark from the centre along each disk's orientation, and in the title the time and the relative
viscosity the centre-of-mass velocity of that instant gives, ``mu_eff / mu_f`` with
``mu_eff = f_p w^2 / (12 v_com)`` of (12) (instantaneous: it fluctuates about the run's steady
value).

Videos: MP4 through ffmpeg (the ``video`` extra installs ``imageio-ffmpeg``, which brings an
ffmpeg binary; a system ffmpeg on the PATH is used too), else an animated GIF through Pillow
(matplotlib's own dependency).
"""
from __future__ import annotations

import hashlib
import io
import shutil
from pathlib import Path

import numpy as np

from .scene import SceneError
from .storage import MAX_NPZ_BYTES, atomic_write, read_regular

FIELDS = ("speed", "ux", "vorticity")
#: the most frames a video draws (``--frames`` asks for fewer: evenly spaced)
MAX_FRAMES = 2000
FRAME_KEYS = ("time", "com_velocity", "disk_xy", "disk_angle", "disk_omega", "fluid_velocity", "extent")


def ffmpeg_path() -> str | None:
    """An ffmpeg executable: imageio-ffmpeg's (the ``video`` extra), else one on the PATH, else None."""
    try:
        import imageio_ffmpeg
        return imageio_ffmpeg.get_ffmpeg_exe()
    except Exception:  # noqa: BLE001 - not installed, or its binary missing: try the PATH
        return shutil.which("ffmpeg")


def load_frames(folder):
    """``(result, frames)`` of a run folder: its :class:`refsim.result.Result` and the arrays of its
    ``frames.npz``, checked against the SHA-256 that ``result.json`` records for them.  A run without
    frames, or with frames that are not its own, is a :class:`SceneError` saying what to do."""
    from .result import Result
    folder = Path(folder)
    if not (folder / "result.json").is_file():
        raise SceneError("RUN_DIR", str(folder), "a finished run folder (with result.json)")
    try:
        res = Result.load(folder)
    except (OSError, ValueError, TypeError) as exc:
        raise SceneError("RUN_DIR", str(folder), f"a folder with a readable result.json ({exc})") from None
    meta = res.frames if isinstance(res.frames, dict) else {}
    path = folder / "frames.npz"
    if not meta or not (path.exists() or path.is_symlink()):
        raise SceneError("RUN_DIR", str(folder), "a run that kept frames: run it with --snapshots-every K "
                         "(refsim run ... --snapshots-every 50 --out DIR)")
    data = read_regular(path, MAX_NPZ_BYTES, "frames.npz")
    if hashlib.sha256(data).hexdigest() != meta.get("sha256"):
        raise SceneError("frames.npz", str(path), "the frames written with this result.json (its SHA-256 "
                         "differs: another run's, or damaged)")
    with np.load(io.BytesIO(data), allow_pickle=False) as z:
        if set(z.files) != set(FRAME_KEYS):
            raise SceneError("frames.npz", str(path), f"the arrays {', '.join(FRAME_KEYS)}")
        frames = {k: z[k] for k in z.files}
    n = len(frames["time"])
    if n == 0:
        raise SceneError("frames.npz", str(path), "at least one frame (the run stopped before its first)")
    return res, frames


def carrier_viscosity(res) -> float | None:
    """mu_f, the carrier's dynamic viscosity the method reports (SPH ``mu0``, PD ``mu``), or None."""
    p = res.parameters if isinstance(res.parameters, dict) else {}
    for key in ("mu0", "mu"):
        v = p.get(key)
        if isinstance(v, (int, float)) and np.isfinite(v) and v > 0:
            return float(v)
    return None


def field_values(frames, k: int, field: str) -> np.ndarray:
    """The scalar field ``field`` of frame ``k`` on the frame grid, shape (ny, nx)."""
    u = frames["fluid_velocity"][k].astype(float)
    if field == "speed":
        return np.hypot(u[..., 0], u[..., 1])
    if field == "ux":
        return u[..., 0]
    x0, x1, y0, y1 = frames["extent"]
    ny, nx = u.shape[:2]
    dx, dy = (x1 - x0) / nx, (y1 - y0) / ny
    dvdx = (np.roll(u[..., 1], -1, axis=1) - np.roll(u[..., 1], 1, axis=1)) / (2 * dx)   # periodic in x
    dudy = np.gradient(u[..., 0], dy, axis=0)
    return dvdx - dudy


def _check(field, n_frames, fps):
    if field not in FIELDS:
        raise SceneError("field", field, f"one of {', '.join(FIELDS)}")
    if n_frames is not None and not (isinstance(n_frames, int) and 1 <= n_frames <= MAX_FRAMES):
        raise SceneError("frames", n_frames, f"an integer in [1, {MAX_FRAMES}]")
    if not (isinstance(fps, (int, float)) and np.isfinite(fps) and 0.1 <= fps <= 120):
        raise SceneError("fps", fps, "a number in [0.1, 120]")


class _Painter:
    """One figure whose artists are updated frame by frame."""

    def __init__(self, res, frames, field):
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        from matplotlib.collections import LineCollection, PatchCollection
        from matplotlib.patches import Circle
        self.res, self.frames, self.field = res, frames, field
        x0, x1, y0, y1 = (float(v) for v in frames["extent"])
        self.lx, self.w = x1 - x0, y1 - y0
        radius = np.asarray(res.series.get("proppant_radius", []), dtype=float)
        nb = frames["disk_xy"].shape[1]
        self.radius = radius if radius.size == nb else np.full(nb, res.scene.get("radius_ratio", 0.05) * self.w)
        vals = np.stack([field_values(frames, k, field) for k in range(len(frames["time"]))])
        lim = float(np.nanpercentile(np.abs(vals), 99.5)) or 1.0
        self.fig, self.ax = plt.subplots(figsize=(6.4, 5.2 * self.w / self.lx + 1.6))
        cmap, vmin = ("RdBu_r", -lim) if field == "vorticity" else ("viridis", 0.0 if field == "speed" else -lim)
        self.im = self.ax.imshow(vals[0], origin="lower", extent=(x0, x1, y0, y1), cmap=cmap, vmin=vmin, vmax=lim,
                                 interpolation="bilinear")
        label = {"speed": "fluid speed |v|", "ux": "fluid velocity along the flow", "vorticity": "vorticity"}[field]
        self.fig.colorbar(self.im, ax=self.ax, label=label, shrink=0.8, pad=0.03)
        om = frames["disk_omega"]
        self.om_lim = float(np.max(np.abs(om))) if om.size and np.max(np.abs(om)) > 0 else 1.0
        self.cmap_disk = plt.get_cmap("coolwarm")
        self.circles = PatchCollection([Circle((0, 0), r) for r in np.tile(self.radius, 3)], edgecolor="k",
                                       linewidth=0.4, cmap=self.cmap_disk, clim=(-self.om_lim, self.om_lim))
        self.ax.add_collection(self.circles)
        if nb:
            from matplotlib.ticker import MaxNLocator
            cb = self.fig.colorbar(self.circles, ax=self.ax, label="disk angular velocity", shrink=0.7, pad=0.1,
                                   orientation="horizontal")
            cb.ax.xaxis.set_major_locator(MaxNLocator(5))
            cb.formatter.set_powerlimits((-2, 3))
        self.marks = LineCollection([], colors="k", linewidths=0.8)
        self.ax.add_collection(self.marks)
        self.ax.set(xlim=(x0, x1), ylim=(y0, y1), xlabel="x (flow)", ylabel="y")
        self.ax.set_aspect("equal")
        self.mu_f = carrier_viscosity(res)
        self.vals = vals
        self.fig.tight_layout()

    def draw(self, k: int):
        from matplotlib.patches import Circle
        fr = self.frames
        self.im.set_data(self.vals[k])
        xy = fr["disk_xy"][k].astype(float)
        ang = fr["disk_angle"][k].astype(float)
        x = np.mod(xy[:, 0], self.lx)
        centres = np.concatenate([np.c_[x + s, xy[:, 1]] for s in (-self.lx, 0.0, self.lx)])  # periodic images
        radii = np.tile(self.radius, 3)
        self.circles.set_paths([Circle(tuple(c), r) for c, r in zip(centres, radii)])
        self.circles.set_array(np.tile(fr["disk_omega"][k].astype(float), 3))
        tips = centres + np.tile(self.radius[:, None] * np.c_[np.cos(ang), np.sin(ang)], (3, 1))
        self.marks.set_segments(np.stack([centres, tips], axis=1))
        t, v = float(fr["time"][k]), float(fr["com_velocity"][k])
        res = self.res
        head = f"{res.method}, c = {res.concentration:.3f}, N = {res.n_particles}\nt = {t:.4g}"
        if v > 0 and res.f_p > 0:
            mu = res.f_p * res.channel_width ** 2 / (12.0 * v)
            head += (f", mu_eff/mu_f = {mu / self.mu_f:.3f}" if self.mu_f else f", mu_eff = {mu:.4g}") + " (from v_com(t))"
        self.ax.set_title(head, fontsize=9)
        return self.im, self.circles, self.marks


def _pick(n: int, n_frames: int | None) -> np.ndarray:
    """Indices of ``n_frames`` frames (all, by default) evenly spaced over ``n``."""
    if n_frames is None or n_frames >= n:
        return np.arange(min(n, MAX_FRAMES)) if n <= MAX_FRAMES else np.unique(np.linspace(0, n - 1, MAX_FRAMES).round().astype(int))
    return np.unique(np.linspace(0, n - 1, n_frames).round().astype(int))


def animate(folder, out=None, *, n_frames: int | None = None, fps: float = 10.0, field: str = "speed") -> tuple[Path, str]:
    """Write the video of run ``folder`` to ``out`` (default ``folder/animation.mp4`` when ffmpeg is
    available, else ``folder/animation.gif``); return ``(path, writer)`` with writer ``"ffmpeg"`` or
    ``"pillow"``.  An ``out`` ending in ``.mp4`` without ffmpeg is refused (SceneError) before work."""
    _check(field, n_frames, fps)
    ff = ffmpeg_path()
    if out is None:
        out = Path(folder) / ("animation.mp4" if ff else "animation.gif")
    out = Path(out)
    suffix = out.suffix.lower()
    if suffix not in (".mp4", ".gif"):
        raise SceneError("out", str(out), "a file ending in .mp4 or .gif")
    if suffix == ".mp4" and not ff:
        raise SceneError("out", str(out), "ffmpeg for an MP4 (pip install 'refsim[video]', or ffmpeg on the PATH); "
                         "or a .gif")
    res, frames = load_frames(folder)
    from matplotlib import animation, rcParams
    painter = _Painter(res, frames, field)
    idx = _pick(len(frames["time"]), n_frames)
    anim = animation.FuncAnimation(painter.fig, painter.draw, frames=list(idx), blit=False)
    if suffix == ".mp4":
        rcParams["animation.ffmpeg_path"] = ff
        writer, name = animation.FFMpegWriter(fps=fps, codec="libx264", extra_args=["-pix_fmt", "yuv420p"]), "ffmpeg"
    else:
        writer, name = animation.PillowWriter(fps=fps), "pillow"
    tmp = out.with_name(f".{out.name}.partial{suffix}")
    try:
        anim.save(str(tmp), writer=writer, dpi=100 if suffix == ".mp4" else 72)
        data = tmp.read_bytes()
    finally:
        tmp.unlink(missing_ok=True)
        import matplotlib.pyplot as plt
        plt.close(painter.fig)
    atomic_write(out, lambda fh: fh.write(data))
    return out, name


def still(folder, out, *, at: float | None = None, field: str = "speed") -> Path:
    """Write one frame of run ``folder`` (the last, or the one nearest time ``at``) to the PNG ``out``."""
    _check(field, None, 10.0)
    res, frames = load_frames(folder)
    t = frames["time"]
    k = len(t) - 1 if at is None else int(np.argmin(np.abs(t - at)))
    painter = _Painter(res, frames, field)
    painter.draw(k)
    buf = io.BytesIO()
    painter.fig.savefig(buf, format="png", dpi=110)
    import matplotlib.pyplot as plt
    plt.close(painter.fig)
    atomic_write(Path(out), lambda fh: fh.write(buf.getvalue()))
    return Path(out)
