"""Files written whole or not at all."""
from __future__ import annotations

import contextlib
import glob
import hashlib
import io
import json
import os
import re
import shlex
import stat
import tempfile
import threading
from pathlib import Path

import numpy as np

from .scene import SceneError, saved_scene

#: the checkpoint of a stopped run in its folder (data only, :mod:`refsim.checkpoint`)
CHECKPOINT = "checkpoint.npz"
#: the pickled checkpoint of refsim before the data-only format: never read, refused by name
LEGACY_CHECKPOINT = "checkpoint.pkl"


#: the random part :func:`tempfile.mkstemp` puts in a name (8 characters of its alphabet; tests use others)
_TEMP_PART = r"[A-Za-z0-9_]{1,32}"


def _is_regular(p: Path) -> bool:
    """``p`` is a regular file itself (not a link, a folder, a FIFO or a device)."""
    try:
        return stat.S_ISREG(os.lstat(p).st_mode)
    except OSError:
        return False


def temp_files(path) -> list[Path]:
    """The temporary files :func:`atomic_write` makes for ``path`` (left behind only by a kill): regular
    files named ``.NAME.XXXXXXXX.tmp`` exactly, never a link or another file that merely looks alike."""
    path = Path(path)
    pat = re.compile(rf"^\.{re.escape(path.name)}\.{_TEMP_PART}\.tmp$")
    return sorted(p for p in path.parent.glob(f".{glob.escape(path.name)}.*.tmp")
                  if pat.match(p.name) and _is_regular(p))


def remove_temp_files(folder, names) -> None:
    """Remove the temporaries a killed :func:`atomic_write` of ``folder/NAME`` left, for each NAME in
    ``names`` (:func:`temp_files`); nothing else in ``folder`` is touched."""
    for name in names:
        for tmp in temp_files(Path(folder) / name):
            try:
                tmp.unlink()
            except OSError:
                pass


#: the largest JSON file refsim reads (sweep.json, result.json, a correlation): 64 MiB
MAX_JSON_BYTES = 64 * 2 ** 20
#: the largest arrays.npz refsim reads beside a result.json: 4 GiB
MAX_NPZ_BYTES = 4 * 2 ** 30


def open_regular(path, limit: int | None = None, what: str = "file"):
    """``path`` opened for reading as a binary file object, if it is a regular file (a link to one is
    followed) of at most ``limit`` bytes (None: any size).  Opened without blocking, so a FIFO never
    hangs; a FIFO, a device (``/dev/zero``), a folder or a bigger file is an :class:`OSError` saying
    so, before anything is read."""
    path = Path(path)
    fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0))
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            kind = ("a FIFO" if stat.S_ISFIFO(st.st_mode) else "a folder" if stat.S_ISDIR(st.st_mode)
                    else "a device" if stat.S_ISCHR(st.st_mode) or stat.S_ISBLK(st.st_mode) else "not a regular file")
            raise OSError(f"{path} is {kind}, not a regular {what}")
        if limit is not None and st.st_size > limit:
            raise OSError(f"{path} has {st.st_size} bytes, more than the {limit} a {what} may have")
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


def read_regular(path, limit: int, what: str = "file") -> bytes:
    """The bytes of the regular file ``path``, at most ``limit`` of them (:func:`open_regular`: no FIFO,
    device, folder or bigger file; a file that grows past ``limit`` while read is refused too)."""
    with open_regular(path, limit, what) as fh:
        data = fh.read(limit + 1)
    if len(data) > limit:
        raise OSError(f"{path} grew past the {limit} bytes a {what} may have")
    return data


def _no_duplicates(pairs):
    d = {}
    for k, v in pairs:
        if k in d:
            raise ValueError(f"duplicate key {k!r}")
        d[k] = v
    return d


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


def atomic_write_npz(path, **arrays) -> str:
    """Write ``arrays`` to the ``.npz`` file ``path`` atomically; return the SHA-256 (hex) of its bytes."""
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    data = buf.getvalue()
    atomic_write_bytes(path, data)
    return hashlib.sha256(data).hexdigest()


def read_json(path, limit: int = MAX_JSON_BYTES):
    """The JSON document in the regular file ``path`` (:func:`read_regular`: no FIFO, device or file
    over ``limit`` bytes).  Raises :class:`OSError` for those, :class:`ValueError` for text that is not
    JSON, an object with a key twice, or nesting deeper than Python can parse (no RecursionError)."""
    data = read_regular(path, limit, "JSON file")
    try:
        return json.loads(data.decode("utf-8"), object_pairs_hook=_no_duplicates)
    except RecursionError:
        raise ValueError(f"{path}: JSON nested too deeply") from None
    except UnicodeDecodeError as exc:
        raise ValueError(f"{path}: not UTF-8 text ({exc})") from None


#: the lock file of a folder a run or a sweep is writing into (:func:`folder_lock`)
LOCK = ".lock"
#: what a refsim run folder may hold besides temporaries of its own writes
RUN_FILES = ("result.json", "arrays.npz", "checkpoint.npz", "checkpoint.pkl", "run.png", LOCK)


def as_path(value, field: str = "out") -> Path:
    """``value`` as a :class:`~pathlib.Path`; anything but a str or path-like (an integer would name a
    file descriptor) is a :class:`refsim.SceneError` naming ``field``."""
    if not isinstance(value, (str, os.PathLike)):
        raise SceneError(field, value, "a path (str or os.PathLike)")
    return Path(value)


def writable_folder(out, field: str = "out") -> Path:
    """Create the folder ``out`` if needed and make sure this process can write there (probed by
    writing and removing a file), before any work; returns it as a Path.  Refused (a
    :class:`refsim.SceneError` naming ``field``, exit 2): not a path, a file or a dangling symbolic
    link of that name, a folder that cannot be created or written."""
    out = as_path(out, field)
    if out.is_symlink() and not out.exists():
        raise SceneError(field, str(out), "a folder (a dangling symbolic link of that name exists)")
    if out.exists() and not out.is_dir():
        raise SceneError(field, str(out), "a folder (a file of that name exists)")
    if not out.exists():   # a/rel/../x would leave a stray a/rel: every folder before a '..' must exist
        parts = out.parts
        for k, part in enumerate(parts):
            if part == ".." and k and not Path(*parts[:k]).is_dir():
                raise SceneError(field, str(out), f"a path whose folders before '..' exist ({Path(*parts[:k])} "
                                 "does not; write the path without '..')")
    try:
        out.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".probe.", suffix=".tmp", dir=out)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise SceneError(field, str(out), f"a folder refsim can create and write ({exc.strerror or exc})") from None
    return out


def writable_file(path, field: str) -> Path:
    """Check before any work that the file ``path`` can be written (atomically, by :func:`atomic_write`):
    it is no folder and its folder passes :func:`writable_folder` (created if missing)."""
    p = as_path(path, field)
    if p.is_dir():
        raise SceneError(field, str(path), "a file (a folder of that name exists)")
    try:
        writable_folder(p.parent, field)
    except SceneError as exc:
        raise SceneError(field, str(path), f"a file in {exc.allowed} ({p.parent})") from None
    return p


def _lock_pid(path: Path):
    """The pid written in the lock file ``path``, or None."""
    try:
        return int(path.read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return None


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:          # e.g. another user's process: alive
        return True
    return True


@contextlib.contextmanager
def folder_lock(out, what: str = "refsim run"):
    """Hold ``out/.lock`` (holding this process's pid) while a run or a sweep writes into the existing
    folder ``out``; another one is refused with a :class:`refsim.SceneError` naming the folder and the
    pid that holds it (exit 2).  The lock is an ``flock`` the OS drops when its process dies, even by
    ``kill -9``, so a lock file a dead process left behind is stale and taken over; where there is no
    ``flock`` (Windows) a lock file whose pid is not alive is.  The file is removed on release."""
    out = Path(out)
    path = out / LOCK

    def refuse(pid):
        holder = "another process" if pid is None else f"process {pid}"
        raise SceneError("out", str(out), f"a folder no other {what} is running in ({holder} holds {path}; "
                         "wait for it to end or stop it, or choose another --out)")
    try:
        import fcntl
    except ImportError:
        fcntl = None
    while True:
        if fcntl is None:
            try:
                fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_RDWR, 0o644)
            except FileExistsError:
                pid = _lock_pid(path)
                if pid is not None and _pid_alive(pid):
                    refuse(pid)
                path.unlink(missing_ok=True)         # stale: its process is gone
                continue
            fh = os.fdopen(fd, "r+")
            break
        fh = open(path, "a+")
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            fh.close()
            refuse(_lock_pid(path))
        try:
            same = os.path.samestat(os.fstat(fh.fileno()), os.stat(path))
        except FileNotFoundError:
            same = False
        if same:
            break
        fh.close()           # its holder removed it as we opened it: take the new one
    try:
        fh.seek(0)
        fh.truncate()
        fh.write(f"{os.getpid()}\n")
        fh.flush()
        yield path
    finally:
        try:
            path.unlink()
        except OSError:
            pass
        fh.close()


def check_out_folder(out, scene, overwrite: bool = False) -> None:
    """Check ``out`` for a run of ``scene`` before any work, and make sure it can be written.

    ``out`` may be new, empty, or a refsim run folder holding a result of the same scene; refused
    (a :class:`refsim.SceneError`, exit 2) are: a file or a dangling symlink of that name, a folder
    holding another scene's result or a stopped run (continue it with ``--resume``) unless
    ``overwrite``, a non-empty folder that is no refsim run folder (unless ``overwrite``), and a folder
    that cannot be created or written (:func:`writable_folder`).  Temporaries a killed
    write left behind are removed."""
    out = writable_folder(out)
    for name in RUN_FILES:               # a folder where refsim writes a file: the run's end would fail
        p = out / name
        if p.is_dir() and not p.is_symlink():
            raise SceneError("out", str(out), f"a run folder whose {name} is a file, not a folder: delete it "
                             f"(rm -r {shlex.quote(str(p))}) and run the same command again")
    if not overwrite:
        own = {t.name for n in RUN_FILES for t in temp_files(out / n)}
        names = [p.name for p in out.iterdir() if p.name not in own]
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
            if not isinstance(old, dict) or saved_scene(old) != saved_scene(scene.to_dict()):
                raise SceneError("out", str(out), "a folder without another scene's result "
                                 "(use --overwrite to replace it, or choose another --out)")
        if (out / CHECKPOINT).exists():
            raise SceneError("out", str(out), "a folder without a stopped run "
                             "(continue it with `refsim run --resume DIR`, or --overwrite)")
        if (out / LEGACY_CHECKPOINT).exists():
            raise SceneError("out", str(out), f"a folder without the {LEGACY_CHECKPOINT} of an older refsim "
                             "(which cannot be resumed: delete it, or --overwrite)")
    remove_temp_files(out, RUN_FILES)        # only those of refsim's own writes
