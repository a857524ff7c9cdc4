"""The :class:`Result` of a run, written as ``DIR/result.json`` plus ``DIR/arrays.npz``."""
from __future__ import annotations

import hashlib
import io
import zipfile
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from .scene import SceneError
from .storage import (
    MAX_NPZ_BYTES,
    atomic_write_json,
    atomic_write_npz,
    read_json,
    read_regular,
)

#: the key of ``result.json`` holding the SHA-256 of the ``arrays.npz`` written with it
ARRAYS_DIGEST = "arrays_sha256"


@dataclass
class Result:
    """Everything a run reports.  Velocities are x components, along the flow.

    ``v_av`` is the time average of the centre-of-mass velocity over the steady part
    (equal to the average profile velocity in steady state, section 4), ``mu_eff`` the
    effective viscosity (12) ``f_p w^2 / (12 v_av)`` with ``f_p = rho_s g`` held fixed
    by the body-force renormalisation of section 4.  ``*_stderr`` are standard errors
    from block averaging of the correlated series.  ``v_av_layers`` is the plain mean of the
    layer velocities (a volume average); it differs from the mass-weighted ``v_av`` when
    rho_p != rho_f and the disks are not spread evenly across the channel.
    """

    method: str
    concentration: float
    n_particles: int
    seed: int
    steps: int
    dt: float
    time: float
    channel_width: float
    channel_width_definition: str
    body_force: float
    density: float
    f_p: float
    v_av: float
    v_av_stderr: float
    mu_eff: float
    mu_eff_stderr: float
    parabola_deviation: float
    profile: dict
    wall_seconds: float
    particle_steps_per_second: float
    refsim_version: str
    steady_from_time: float = 0.0
    hydrodynamic_width: float = float("nan")
    v_max: float = float("nan")
    v_av_layers: float = float("nan")
    n_total: int = 0
    n_proppant: int = 0
    concentration_requested: float = 0.0
    stopped_because: str = ""
    #: the rule the run followed: ``"steps"``, ``"time"``, ``"until_steady"`` (also for a scene that
    #: gives neither steps nor time: ``scene.until_steady`` is what was asked), ``"closed form"``
    stopping_rule: str = ""
    scene: dict = field(default_factory=dict)
    parameters: dict = field(default_factory=dict)
    snapshots: list = field(default_factory=list)
    series: dict = field(default_factory=dict, repr=False)
    #: how the run ended its start-up transient (until-steady runs): ``rule`` ("assumed" or
    #: "measured"), ``end`` (the time the average could start from), ``min_time`` (the method's
    #: bound) and, when measured, the fitted decay time ``tau`` with its interval and ``reading``
    transient: dict = field(default_factory=dict)
    #: the stopping rule in force, as resolved values (never a default flag): ``rule`` as
    #: :attr:`stopping_rule`; a fixed run's ``max_steps`` and ``max_time`` (= max_steps dt); an
    #: until-steady run's ``rtol``, ``max_time`` cap (the scene's or the method's default),
    #: ``min_time`` (the transient bound it waits for) and ``check_every`` (steps between checks);
    #: empty in a result of an older refsim
    stopping: dict = field(default_factory=dict)
    #: the frames kept for ``refsim animate`` (``Scene.snapshots_every``): ``file`` (frames.npz beside
    #: result.json), ``count``, ``every`` (steps), ``grid`` (cells of the fluid velocity, y then x) and
    #: ``sha256`` of the file; empty without frames
    frames: dict = field(default_factory=dict)
    #: the frames' arrays (:meth:`refsim.observers.Frames.arrays`), written as ``frames.npz``
    frame_arrays: dict = field(default_factory=dict, repr=False)
    #: CPU time of the run loop (``time.process_time``: the process's own, whatever else shares the
    #: machine; ``wall_seconds`` is an upper bound on it); NaN in a result of an older refsim
    cpu_seconds: float = float("nan")
    #: the pair loops that ran (:mod:`refsim.kernels`): ``"numpy"`` or ``"compiled"``; ``""`` in a
    #: result of an older refsim (NumPy: the only kernel then)
    kernel: str = ""
    #: numba's version when ``kernel = "compiled"``, else ``""``
    numba_version: str = ""
    #: threads of the pair loops (the compiled twins are serial: 1); 0 in a result of an older refsim
    threads: int = 0

    def __post_init__(self):
        if not self.stopping_rule and self.stopped_because == "closed form":
            self.stopping_rule = "closed form"
        if not self.stopping and self.stopping_rule == "closed form":
            self.stopping = {"rule": "closed form"}

    def to_dict(self, with_series: bool = False) -> dict:
        d = asdict(self)
        d.pop("frame_arrays")
        if not with_series:
            d.pop("series")
        if not self.snapshots:
            d.pop("snapshots")
        return d

    def save(self, out) -> Path:
        """Write ``arrays.npz`` (the series) and then ``result.json`` into folder ``out``, each atomically,
        as one commit: ``result.json``, written last, holds the SHA-256 of the ``arrays.npz`` written
        with it (:data:`ARRAYS_DIGEST`), so a kill between the two writes (an ``--overwrite`` of
        another scene's result) leaves a pair :meth:`load` refuses, never one it mixes."""
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        arrays = {k: np.asarray(v) for k, v in self.series.items()}
        arrays["profile_y"] = np.asarray(self.profile.get("y", []))
        arrays["profile_v"] = np.asarray(self.profile.get("v", []))
        if self.frame_arrays:
            self.frames["sha256"] = atomic_write_npz(out / "frames.npz", **self.frame_arrays)
        digest = atomic_write_npz(out / "arrays.npz", **arrays)
        atomic_write_json(out / "result.json", {**self.to_dict(), ARRAYS_DIGEST: digest})
        return out / "result.json"

    @classmethod
    def load(cls, path) -> "Result":
        """Read ``result.json`` (a folder or the file) and the ``arrays.npz`` beside it, if there, as
        ``series`` (``allow_pickle=False``).  An ``arrays.npz`` that is not the one written with the
        ``result.json`` (its SHA-256 differs from :data:`ARRAYS_DIGEST`) is a
        :class:`refsim.SceneError`; a ``result.json`` of an older refsim, without the digest, is
        read as before.  A file that is not there is Python's ``FileNotFoundError`` (or
        ``NotADirectoryError``, ``IsADirectoryError``); anything else unreadable (a FIFO or device,
        over its size cap, not JSON, nested too deeply, not an npz, fields of the wrong kind) is a
        :class:`refsim.SceneError` naming the file."""
        try:
            return cls._load(path)
        except (FileNotFoundError, NotADirectoryError, IsADirectoryError):
            raise                                    # Python's own error, naming the file
        except (OSError, ValueError, TypeError, RecursionError, zipfile.BadZipFile, KeyError) as exc:
            if isinstance(exc, SceneError):
                raise
            raise SceneError("result", str(path), f"a readable result.json and arrays.npz ({type(exc).__name__}: "
                             f"{str(exc)[:200]})") from None

    @classmethod
    def _load(cls, path) -> "Result":
        path = Path(path)
        res = path / "result.json" if path.is_dir() else path
        d = read_json(res)
        if not isinstance(d, dict):
            raise ValueError(f"{res} holds a JSON {type(d).__name__}, not an object")
        npz = res.parent / "arrays.npz"
        series = {}
        if npz.exists() or npz.is_symlink():
            data = read_regular(npz, MAX_NPZ_BYTES, "arrays.npz")   # no FIFO, device or unbounded read
            want = d.get(ARRAYS_DIGEST)
            if want is not None and hashlib.sha256(data).hexdigest() != want:
                raise SceneError("result", str(res), f"a result.json beside the arrays.npz written with it ({npz} "
                                 "is another one: a run was stopped between writing the two; run it again)")
            with np.load(io.BytesIO(data), allow_pickle=False) as z:
                series = {k: z[k] for k in z.files if not k.startswith("profile_")}
        d = {k: (float("nan") if v is None and k in _FLOAT_FIELDS else v) for k, v in d.items()}
        known = {f for f in cls.__dataclass_fields__}
        return cls(**{k: v for k, v in d.items() if k in known}, series=series)


_FLOAT_FIELDS = {k for k, f in Result.__dataclass_fields__.items() if f.type in ("float", float)}
