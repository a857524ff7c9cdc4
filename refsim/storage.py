"""Files written whole or not at all."""
from __future__ import annotations

import io
import json
import os
import tempfile
import threading
from pathlib import Path

import numpy as np

#: the checkpoint of a stopped run in its folder (data only, :mod:`refsim.checkpoint`)
CHECKPOINT = "checkpoint.npz"
#: the pickled checkpoint of refsim before the data-only format: never read, refused by name
LEGACY_CHECKPOINT = "checkpoint.pkl"


def temp_files(path) -> list[Path]:
    """The temporary files :func:`atomic_write` makes for ``path`` (left behind only by a kill)."""
    path = Path(path)
    return sorted(path.parent.glob(f".{path.name}.*.tmp"))


_UMASK_LOCK = threading.Lock()


def current_umask() -> int:
    """The process umask, read without changing it where the system tells it (Linux
    ``/proc/self/status``); elsewhere set and restored at once under a lock."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    with _UMASK_LOCK:
        mask = os.umask(0o022)
        os.umask(mask)
    return mask


def atomic_write(path, write) -> None:
    """Create ``path`` atomically: ``write(fh)`` fills a temporary file in the same folder, which is
    fsynced and renamed over ``path`` (then the folder is fsynced).  A kill at any moment leaves
    the old file or the new one, never a mix (at worst a stray ``.NAME.*.tmp``, see :func:`temp_files`).
    The file gets the mode ``open()`` would give it, ``0o666 & ~umask``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            if hasattr(os, "fchmod"):  # mkstemp makes 0600 whatever the umask; open() would give 0666 & ~umask
                os.fchmod(fh.fileno(), 0o666 & ~current_umask())
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    try:  # make the rename itself durable
        dfd = os.open(path.parent, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(dfd)
    except OSError:
        pass
    finally:
        os.close(dfd)


def atomic_write_bytes(path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (temporary file in the same folder, fsync, rename)."""
    atomic_write(path, lambda fh: fh.write(data))


def _default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.bool_):
        return bool(o)
    if isinstance(o, tuple):
        return list(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def _clean(o):
    """Replace non-finite floats by None so the JSON is standard."""
    if isinstance(o, float):
        return o if np.isfinite(o) else None
    if isinstance(o, dict):
        return {k: _clean(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_clean(v) for v in o]
    return o


def atomic_write_json(path, obj) -> None:
    text = json.dumps(_clean(json.loads(json.dumps(obj, default=_default))), indent=2, allow_nan=False)
    atomic_write_bytes(path, (text + "\n").encode())


def atomic_write_npz(path, **arrays) -> None:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    atomic_write_bytes(path, buf.getvalue())


def read_json(path):
    with open(path) as fh:
        return json.load(fh)


#: what a refsim run folder may hold besides temporaries of its own writes
RUN_FILES = ("result.json", "arrays.npz", "checkpoint.npz", "checkpoint.pkl", "run.png", ".lock")


def check_out_folder(out, scene, overwrite: bool = False) -> None:
    """Check ``out`` for a run of ``scene`` before any work, and make sure it can be written.

    ``out`` may be new, empty, or a refsim run folder holding a result of the same scene; refused
    (a :class:`refsim.SceneError`, exit 2) are: a file or a dangling symlink of that name, a folder
    holding another scene's result or a stopped run (continue it with ``--resume``) unless
    ``overwrite``, a non-empty folder that is no refsim run folder (unless ``overwrite``), and a folder
    that cannot be created or written (probed by writing and removing a file).  Temporaries a killed
    write left behind are removed."""
    from .scene import SceneError
    out = Path(out)
    if out.is_symlink() and not out.exists():
        raise SceneError("out", str(out), "a folder (a dangling symbolic link of that name exists)")
    if out.exists() and not out.is_dir():
        raise SceneError("out", str(out), "a folder (a file of that name exists)")
    if out.exists() and not overwrite:
        names = [p.name for p in out.iterdir() if not (p.name.startswith(".") and p.name.endswith(".tmp"))]
        foreign = sorted(n for n in names if n not in RUN_FILES)
        if foreign:
            raise SceneError("out", str(out), f"an empty folder or a refsim run folder (it holds {foreign[0]!r}"
                             f"{' and more' if len(foreign) > 1 else ''}; choose another --out, or --overwrite)")
        res = out / "result.json"
        if res.exists():
            try:
                old = read_json(res).get("scene", {})
            except (OSError, ValueError, AttributeError):
                old = {}
            from .scene import saved_scene
            if not isinstance(old, dict) or saved_scene(old) != saved_scene(scene.to_dict()):
                raise SceneError("out", str(out), "a folder without another scene's result "
                                 "(use --overwrite to replace it, or choose another --out)")
        if (out / CHECKPOINT).exists():
            raise SceneError("out", str(out), "a folder without a stopped run "
                             "(continue it with `refsim run --resume DIR`, or --overwrite)")
        if (out / LEGACY_CHECKPOINT).exists():
            raise SceneError("out", str(out), f"a folder without the {LEGACY_CHECKPOINT} of an older refsim "
                             "(which cannot be resumed: delete it, or --overwrite)")
    try:
        out.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".probe.", suffix=".tmp", dir=out)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise SceneError("out", str(out), f"a folder refsim can create and write ({exc.strerror or exc})") from None
    for tmp in list(out.glob(".*.tmp")):
        try:
            tmp.unlink()
        except OSError:
            pass
