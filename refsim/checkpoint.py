"""Data-only checkpoints: the state of a running :class:`refsim.runner.Run` without any code.

Size: one module on purpose. It is one file format: the writer and the verifying reader must change
together, line for line; split, a change to one could silently break the other.

A checkpoint is one ``.npz`` file (written whole or not at all, :func:`refsim.storage.atomic_write`),
holding

* ``meta``: UTF-8 JSON (as a ``uint8`` array) with the format name and version, the scene, a hash
  of the scene, the *state tree* (below), the dtype and shape of every array, and a SHA-256
  ``digest`` over all of it;
* ``a0``, ``a1``, ...: the numeric arrays of the state, plain ``.npy`` members.

**Saving** walks the object graph of the run (every attribute of every object reachable from it,
lists, tuples, dicts, NumPy arrays and scalars, the random generator's ``bit_generator.state``)
and records each value by its place in the graph.  ``__getstate__`` is not consulted: it serves
pickling, and may drop state a resume needs to stay bit-identical (the SPH force drops the densities
its stability check reads before the next force evaluation).  Shared objects are written once and referred
to (so ``sim.bodies`` and the SPH force's ``bodies`` stay one object).  A neighbour-pair list is
saved as its pair indices (their order matters for floating-point sums) and rebuilt with
:class:`refsim.pairs.Pairs`; a scene is saved as its hash; functions, classes and modules (code,
not state) only by name.  A class may list attributes that are pure caches, rebuilt on first use,
in ``checkpoint_transient``: they are not saved and are ``None`` after a resume; attributes it
gained after checkpoints of it were first written, in ``checkpoint_added``: a checkpoint without one
keeps the fresh build's value (an older run stays resumable); and attributes its build derives from
the scene (time step, run length, body force, watch interval, thermostat layers, neighbour finder,
masses, ...), in ``checkpoint_derived``: they are not state, so the checkpoint's value must equal
the fresh build's (compared value for value, arrays and nested objects included) or the checkpoint
is refused naming the attribute (its digest is a checksum, not a signature: anyone can edit a value
and recompute it).  A frozen dataclass is derived as a whole.  A list of 8 or more floats (an
observer's series) is saved as one ``float64`` array, not as JSON text in the manifest.

**Loading** never unpickles, never evaluates, never imports anything named in the file.  The file
is checked before any array is read (a zip archive of uncompressed ``.npy`` members, exactly the
declared ones, each of the declared plain dtype and shape; no object arrays; ``allow_pickle=False``),
then its digest, format version and scene hash.  The caller then builds a *fresh* run from the
scene exactly as a new run is built (:func:`refsim.runner.start_run`) and :func:`restore` lays
the saved values onto that fresh graph: every object must be there, of the same class, with the
same attributes; arrays must have the fresh array's dtype.  Anything else is refused with a
:class:`CheckpointError` (a :class:`refsim.SceneError`: exit code 2 on the command line).

What a crafted checkpoint can do is therefore bounded by what data can do: numbers in the run
can be wrong, but no code named or carried by the file is ever run.
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import re
import types
import zipfile
from pathlib import Path

import numpy as np

from .pairs import Pairs
from .scene import Scene, SceneError, scene_from_mapping, validate
from .storage import atomic_write, open_regular
from .version import __version__

FORMAT = "refsim-checkpoint"
#: bump when the layout of the file or of the state tree changes: older files are then refused
#: (3: lists of floats as arrays; version 2 files, which hold them as JSON, are still read)
FORMAT_VERSION = 3
READ_VERSIONS = (2, 3)
#: the largest manifest read (JSON text; a version 2 file carries its series in it)
MAX_MANIFEST_BYTES = 256 * 2 ** 20
#: a list of at least this many floats is saved as one float64 array
FLOAT_LIST_MIN = 8
META = "meta"
#: dtype kinds an array of a checkpoint may have (bool, integers, floats, complex, text)
ARRAY_KINDS = "biufcU"
_MEMBER = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*\.npy$")
_ABSENT = object()
_CODE = (types.FunctionType, types.BuiltinFunctionType, types.ModuleType, type, np.ufunc)


class CheckpointError(SceneError):
    """A checkpoint that cannot be resumed: unreadable, damaged, of another format version or
    scene, or not matching the run its scene builds.  Says which file and why."""

    def __init__(self, path, problem: str):
        self.field, self.value, self.allowed = "resume", str(path), problem
        self.path, self.problem = str(path), problem
        ValueError.__init__(self, f"checkpoint {path}: {problem}")

    def __reduce__(self):  # picklable across process pools
        return (CheckpointError, (self.path, self.problem))


#: scene fields that do not enter the scene hash: the pair kernel (:mod:`refsim.kernels`) changes how
#: the numbers are computed, not what they are, so a checkpoint resumes with either kernel, and one
#: written before the field existed keeps its hash
HASH_EXCLUDED = ("kernel",)
#: fields added to the scene later, hashed only when set: a checkpoint written before one existed
#: keeps its hash (a frame recorder, ``snapshots_every``, is state of the run when set)
HASH_IF_SET = {"snapshots_every": None}


def scene_hash(scene) -> str:
    """SHA-256 of the scene's fields (canonical JSON), but :data:`HASH_EXCLUDED`."""
    d = scene.to_dict() if isinstance(scene, Scene) else scene
    d = {k: v for k, v in d.items() if k not in HASH_EXCLUDED and not (k in HASH_IF_SET and v == HASH_IF_SET[k])}
    text = json.dumps(json.loads(json.dumps(d)), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def _type_name(cls) -> str:
    return f"{cls.__module__}.{cls.__qualname__}"


#: classes that moved since checkpoints were first written: the name an older checkpoint records ->
#: the class's name now (refsim 0.2: the stripe thermostat (16) became core physics), so that a
#: checkpoint written before the move resumes
MOVED = {"refsim_pd.thermostat.StripeBerendsen": "refsim.thermostat.StripeBerendsen"}


def _declared(cls, attr: str) -> frozenset:
    """The attribute names a class and its bases list in ``attr`` (``checkpoint_transient`` or
    ``checkpoint_added``)."""
    names = set()
    for c in cls.__mro__:
        names.update(getattr(c, attr, ()) or ())
    return frozenset(names)


def _transient(cls) -> frozenset:
    return _declared(cls, "checkpoint_transient")


def _derived(cls) -> frozenset:
    """Attributes of ``cls`` derived from the scene by a fresh build (``checkpoint_derived``; every
    field of a frozen dataclass)."""
    names = set(_declared(cls, "checkpoint_derived"))
    params = getattr(cls, "__dataclass_params__", None)
    if params is not None and params.frozen:
        names.update(getattr(cls, "__dataclass_fields__", {}))
    return frozenset(names) - _declared(cls, "checkpoint_state")


def fingerprint(o, _depth=0, _seen=None):
    """A comparable, hashable picture of a value: equal for two values a resume may take as the same
    (numbers by their bits, arrays by dtype, shape and bytes, objects by class and attributes)."""
    if _depth > 200:
        return ("deep",)
    t = type(o)
    if o is None or t in (bool, int, str):
        return (t.__name__, o)
    if t is float:
        return ("float", o.hex() if math.isfinite(o) else repr(o))
    if isinstance(o, np.generic):
        return ("scalar", o.dtype.str, o.tobytes())
    if isinstance(o, np.ndarray):
        return ("array", o.dtype.str, o.shape, np.ascontiguousarray(o).tobytes())
    seen = _seen if _seen is not None else set()
    if id(o) in seen:
        return ("cycle",)
    seen = seen | {id(o)}
    sub = lambda v: fingerprint(v, _depth + 1, seen)  # noqa: E731
    if t in (list, tuple):
        return (t.__name__, tuple(sub(v) for v in o))
    if t is dict:
        return ("dict", tuple((sub(k), sub(v)) for k, v in o.items()))
    if t is slice:
        return ("slice", o.start, o.stop, o.step)
    if isinstance(o, Scene):
        return ("scene", scene_hash(o))
    if isinstance(o, types.MethodType):
        return ("method", o.__func__.__name__, sub(o.__self__))
    if isinstance(o, _CODE):
        return ("code", getattr(o, "__qualname__", getattr(o, "__name__", repr(o))))
    if isinstance(o, np.random.Generator):
        return ("rng", type(o.bit_generator).__name__)
    if hasattr(o, "__dict__"):
        skip = _transient(t)
        return ("object", _type_name(t), tuple((k, sub(v)) for k, v in vars(o).items() if k not in skip))
    return ("other", _type_name(t))


def _short(v) -> str:
    if isinstance(v, np.ndarray):
        return repr(v.tolist()) if v.size <= 4 else f"an array {v.dtype}{list(v.shape)}"
    text = repr(v)
    return text if len(text) <= 60 else text[:57] + "..."


def _pairs_type():
    return Pairs


# =============================================================================== saving
class _Writer:
    def __init__(self):
        self.arrays: dict[str, np.ndarray] = {}
        self.ids: dict[int, int] = {}
        self.alive: list = []          # keeps walked objects alive, so ids stay unique
        self.pairs = _pairs_type()

    def _new_id(self, o) -> int:
        n = len(self.ids)
        self.ids[id(o)] = n
        self.alive.append(o)
        return n

    def _array(self, a: np.ndarray, path: str) -> str:
        if a.dtype.kind not in ARRAY_KINDS or a.dtype.hasobject or a.dtype.fields is not None:
            raise TypeError(f"cannot checkpoint {path}: an array of dtype {a.dtype} (only plain "
                            f"numbers, booleans and text are saved)")
        name = f"a{len(self.arrays)}"
        self.arrays[name] = a           # written before the run moves on: no copy needed
        return name

    def encode(self, o, path: str):
        t = type(o)
        if o is None or t in (bool, int, str):
            return o
        if t is float:
            return o if math.isfinite(o) else {"float": repr(o)}
        if isinstance(o, np.generic):
            if o.dtype.kind not in "biuf":
                raise TypeError(f"cannot checkpoint {path}: a NumPy scalar of dtype {o.dtype}")
            return {"scalar": o.dtype.str, "value": self.encode(o.item(), path)}
        if id(o) in self.ids:
            return {"ref": self.ids[id(o)]}
        if isinstance(o, np.ndarray):
            return {"array": self._array(o, path), "id": self._new_id(o)}
        if t is list:
            n = self._new_id(o)
            if len(o) >= FLOAT_LIST_MIN and all(type(v) is float for v in o):   # a series: one array
                return {"floats": self._array(np.array(o, dtype=np.float64), path), "id": n}
            return {"list": [self.encode(v, f"{path}[{k}]") for k, v in enumerate(o)], "id": n}
        if t is tuple:
            return {"tuple": [self.encode(v, f"{path}[{k}]") for k, v in enumerate(o)]}
        if t is dict:
            n = self._new_id(o)
            return {"dict": [[self.encode(k, f"{path} key"), self.encode(v, f"{path}[{k!r}]")]
                             for k, v in o.items()], "id": n}
        if t is slice:
            return {"slice": [self.encode(v, path) for v in (o.start, o.stop, o.step)]}
        if isinstance(o, np.random.Generator):
            bg = o.bit_generator
            n = self._new_id(o)
            return {"rng": type(bg).__name__, "state": self.encode(bg.state, f"{path}.bit_generator.state"),
                    "id": n}
        if isinstance(o, Scene):
            return {"scene": scene_hash(o), "id": self._new_id(o)}
        if t is self.pairs:
            n = self._new_id(o)
            return {"pairs": [self.encode(o.i, f"{path}.i"), self.encode(o.j, f"{path}.j"),
                              self.encode(o.wrap_x, f"{path}.wrap_x")], "id": n}
        if isinstance(o, types.MethodType):
            return {"method": o.__func__.__name__, "self": self.encode(o.__self__, f"{path}.__self__")}
        if isinstance(o, _CODE):
            return {"code": getattr(o, "__qualname__", getattr(o, "__name__", repr(o)))}
        if not hasattr(o, "__dict__") or any("__slots__" in vars(c) and
                                             set(c.__slots__) - {"__dict__", "__weakref__"}
                                             for c in t.__mro__ if c is not object):
            raise TypeError(f"cannot checkpoint {path}: a {_type_name(t)} (neither data nor an "
                            f"object with attributes)")
        n = self._new_id(o)
        skip = _transient(t)
        state = [[k, self.encode(v, f"{path}.{k}")] for k, v in vars(o).items() if k not in skip]
        return {"object": _type_name(t), "state": state, "id": n}


def _digest(meta: dict, arrays: dict) -> str:
    h = hashlib.sha256(json.dumps(meta, sort_keys=True, separators=(",", ":")).encode())
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(f"|{name}|{a.dtype.str}|{a.shape}|".encode())
        h.update(a.reshape(-1).view(np.uint8))
    return h.hexdigest()


def save(path, root, scene, **info) -> None:
    """Write the state of ``root`` (a run of ``scene``) to ``path`` atomically; ``info``: plain
    JSON numbers shown by :func:`read` (step, time)."""
    w = _Writer()
    tree = w.encode(root, "run")
    meta = {"format": FORMAT, "version": FORMAT_VERSION, "refsim_version": __version__,
            "scene": json.loads(json.dumps(scene.to_dict())), "scene_hash": scene_hash(scene),
            "info": info, "tree": tree,
            "arrays": {k: {"dtype": a.dtype.str, "shape": list(a.shape)} for k, a in w.arrays.items()}}
    meta["digest"] = _digest(meta, w.arrays)
    text = json.dumps(meta, separators=(",", ":"), allow_nan=False)
    members = {META: np.frombuffer(text.encode(), dtype=np.uint8), **w.arrays}

    def write(fh):
        with zipfile.ZipFile(fh, "w", compression=zipfile.ZIP_STORED, allowZip64=True) as zf:
            for name, a in members.items():
                with zf.open(f"{name}.npy", "w", force_zip64=True) as m:
                    np.lib.format.write_array(m, np.ascontiguousarray(a), allow_pickle=False)
    atomic_write(path, write)


# =============================================================================== reading
class Checkpoint:
    """A checkpoint file read and verified: ``scene`` (validated :class:`Scene`), ``scene_hash``,
    ``info`` (step, time) and, for :func:`restore`, the state tree and arrays."""

    def __init__(self, path, scene, meta, arrays):
        self.path, self.scene, self.meta, self.arrays = Path(path), scene, meta, arrays
        self.scene_hash = meta["scene_hash"]
        self.info = meta.get("info", {})
        self.refsim_version = meta.get("refsim_version")


def _read_header(fp, member, path):
    try:
        version = np.lib.format.read_magic(fp)
        if version == (1, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_1_0(fp)
        elif version == (2, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_2_0(fp)
        else:
            raise ValueError(f"npy format {version}")
    except Exception as exc:  # noqa: BLE001 - any malformed header is a damaged file
        raise CheckpointError(path, f"damaged member {member} ({exc})") from None
    return shape, fortran, dtype


def _read_member(zf, info, path, dtype_want=None, shape_want=None) -> np.ndarray:
    name = info.filename
    with zf.open(info) as fp:
        shape, fortran, dtype = _read_header(fp, name, path)
        header_len = fp.tell()
    if dtype.hasobject or dtype.fields is not None or dtype.kind not in ARRAY_KINDS:
        raise CheckpointError(path, f"member {name} is an array of dtype {dtype}; a checkpoint holds "
                              f"plain numbers only (object arrays are refused)")
    if dtype_want is not None and (dtype.str != dtype_want or list(shape) != list(shape_want)):
        raise CheckpointError(path, f"member {name} is {dtype.str}{list(shape)}, its manifest says "
                              f"{dtype_want}{list(shape_want)}")
    count = math.prod(shape)
    if header_len + count * dtype.itemsize != info.file_size:
        raise CheckpointError(path, f"member {name} has {info.file_size - header_len} bytes of data "
                              f"for {count} values of {dtype.itemsize} bytes (truncated or damaged)")
    with zf.open(info) as fp:
        try:
            a = np.lib.format.read_array(fp, allow_pickle=False)
        except Exception as exc:  # noqa: BLE001 - CRC errors, short reads
            raise CheckpointError(path, f"damaged member {name} ({exc})") from None
    return a


def read(path) -> Checkpoint:
    """Read and verify the checkpoint file ``path`` (structure, digest, format, scene hash).

    Raises :class:`CheckpointError` for anything but an intact checkpoint of this format
    version; never runs code from the file."""
    path = Path(path)
    try:
        return _read(path)
    except CheckpointError:
        raise
    except Exception as exc:  # noqa: BLE001 - whatever the bytes, a clean refusal
        raise CheckpointError(path, f"damaged or not a refsim checkpoint ({type(exc).__name__}: {exc})") from None


def _read(path: Path) -> Checkpoint:
    try:                       # a regular file only: a FIFO would hang, a device never end
        fh = open_regular(path, None, "checkpoint")
    except OSError as exc:
        raise CheckpointError(path, f"cannot be read ({exc.strerror or exc})") from None
    with fh:
        return _read_open(path, fh)


def _read_open(path: Path, fh) -> Checkpoint:
    size = os.fstat(fh.fileno()).st_size
    if size == 0:
        raise CheckpointError(path, "the file is empty (a write was interrupted?); start the run again")
    try:
        zf = zipfile.ZipFile(fh)
    except (zipfile.BadZipFile, zipfile.LargeZipFile, OSError, ValueError, EOFError) as exc:
        raise CheckpointError(path, f"not a refsim checkpoint ({exc})") from None
    with zf:
        try:
            infos = zf.infolist()
        except Exception as exc:  # noqa: BLE001
            raise CheckpointError(path, f"not a refsim checkpoint ({exc})") from None
        names = [i.filename for i in infos]
        if len(set(names)) != len(names):
            raise CheckpointError(path, "duplicate members")
        by_name = {}
        for i in infos:
            if not _MEMBER.match(i.filename) or i.compress_type != zipfile.ZIP_STORED \
                    or i.file_size > size or i.flag_bits & 0x1:
                raise CheckpointError(path, f"unexpected member {i.filename!r} (a checkpoint holds "
                                      f"uncompressed .npy arrays only)")
            by_name[i.filename[:-4]] = i
        if META not in by_name:
            raise CheckpointError(path, "not a refsim checkpoint (no manifest)")
        if by_name[META].file_size > MAX_MANIFEST_BYTES:
            raise CheckpointError(path, f"a manifest of {by_name[META].file_size} bytes, more than the "
                                  f"{MAX_MANIFEST_BYTES} a checkpoint's manifest may have")
        raw = _read_member(zf, by_name[META], path)
        if raw.dtype != np.uint8 or raw.ndim != 1:
            raise CheckpointError(path, "malformed manifest")
        try:
            meta = json.loads(raw.tobytes().decode("utf-8"))
        except (UnicodeDecodeError, ValueError, RecursionError) as exc:
            raise CheckpointError(path, f"malformed manifest ({exc})") from None
        if not isinstance(meta, dict) or meta.get("format") != FORMAT:
            raise CheckpointError(path, "not a refsim checkpoint (manifest of another format)")
        if meta.get("version") not in READ_VERSIONS or type(meta.get("version")) is not int:
            raise CheckpointError(path, f"checkpoint format version {meta.get('version')!r}; this refsim "
                                  f"reads versions {', '.join(map(str, READ_VERSIONS))} only (start the run again)")
        declared = meta.get("arrays")
        if not isinstance(declared, dict) or set(declared) != set(by_name) - {META}:
            raise CheckpointError(path, "the arrays in the file are not those of its manifest")
        arrays = {}
        for name, spec in declared.items():
            if not (isinstance(spec, dict) and isinstance(spec.get("dtype"), str)
                    and isinstance(spec.get("shape"), list)):
                raise CheckpointError(path, "malformed manifest")
            arrays[name] = _read_member(zf, by_name[name], path, spec["dtype"], spec["shape"])
    digest = meta.pop("digest", None)
    if not isinstance(digest, str) or _digest(meta, arrays) != digest:
        raise CheckpointError(path, "content hash mismatch: the file was changed or damaged after it "
                              "was written")
    try:
        scene = validate(scene_from_mapping(meta.get("scene")))
    except SceneError as exc:
        raise CheckpointError(path, f"its scene is not valid ({exc})") from None
    except Exception as exc:  # noqa: BLE001 - wrong field types
        raise CheckpointError(path, f"its scene is not valid ({type(exc).__name__}: {exc})") from None
    if scene_hash(scene) != meta.get("scene_hash"):
        raise CheckpointError(path, "the scene does not match the scene hash of the checkpoint")
    return Checkpoint(path, scene, meta, arrays)


# =============================================================================== restoring
class _Mismatch(Exception):
    pass


class _Derived(_Mismatch):
    """A scene-derived value of the checkpoint that is not the fresh build's."""


class _Restorer:
    def __init__(self, ck: Checkpoint):
        self.ck = ck
        self.arrays = dict(ck.arrays)
        self.memo: dict[int, object] = {}
        self.targets: set[int] = set()     # fresh containers/arrays already overwritten
        self.pairs = _pairs_type()

    def _claim(self, fresh) -> bool:
        """Whether ``fresh`` may be overwritten in place (not yet used by another saved value)."""
        if id(fresh) in self.targets:
            return False
        self.targets.add(id(fresh))
        return True

    def _remember(self, node, value):
        n = node.get("id")
        if not isinstance(n, int) or n in self.memo:
            raise _Mismatch("malformed object id")
        self.memo[n] = value

    def restore(self, fresh, node, path):
        t = type(node)
        if node is None or t in (bool, int, float, str):
            return node
        if t is not dict or not node:
            raise _Mismatch(f"{path}: malformed value")
        if "float" in node:
            v = node["float"]
            if v not in ("inf", "-inf", "nan"):
                raise _Mismatch(f"{path}: malformed float")
            return float(v)
        if "scalar" in node:
            dt = np.dtype(node["scalar"]) if isinstance(node["scalar"], str) else None
            v = node.get("value")
            if dt is None or dt.kind not in "biuf" or type(v) not in (bool, int, float, dict):
                raise _Mismatch(f"{path}: malformed scalar")
            return dt.type(self.restore(_ABSENT, v, path))
        if "ref" in node:
            if node["ref"] not in self.memo:
                raise _Mismatch(f"{path}: reference to an unknown object")
            return self.memo[node["ref"]]
        if "array" in node:
            a = self.arrays.pop(node["array"], None) if isinstance(node["array"], str) else None
            if a is None:
                raise _Mismatch(f"{path}: unknown or reused array")
            if isinstance(fresh, np.ndarray):
                if fresh.dtype != a.dtype or fresh.ndim != a.ndim:
                    raise _Mismatch(f"{path}: an array {a.dtype}{list(a.shape)} where a fresh build has "
                                    f"{fresh.dtype}{list(fresh.shape)}")
                if fresh.shape == a.shape and fresh.base is None and fresh.flags.writeable \
                        and self._claim(fresh):
                    np.copyto(fresh, a)
                    a = fresh
            elif fresh is not None and fresh is not _ABSENT:
                raise _Mismatch(f"{path}: an array where a fresh build has a {type(fresh).__name__}")
            self._remember(node, a)
            return a
        if "floats" in node:
            a = self.arrays.pop(node["floats"], None) if isinstance(node["floats"], str) else None
            if a is None or a.dtype != np.float64 or a.ndim != 1:
                raise _Mismatch(f"{path}: unknown, reused or malformed series array")
            self._check_container(fresh, list, path)
            out = fresh if type(fresh) is list and self._claim(fresh) else []
            self._remember(node, out)
            out[:] = a.tolist()
            return out
        if "list" in node:
            self._check_container(fresh, list, path)
            out = fresh if type(fresh) is list and self._claim(fresh) else []
            self._remember(node, out)
            items = node["list"]
            if type(items) is not list:
                raise _Mismatch(f"{path}: malformed list")
            old = list(out)
            new = [self.restore(old[k] if k < len(old) else _ABSENT, v, f"{path}[{k}]")
                   for k, v in enumerate(items)]
            out[:] = new
            return out
        if "tuple" in node:
            items = node["tuple"]
            if type(items) is not list:
                raise _Mismatch(f"{path}: malformed tuple")
            self._check_container(fresh, tuple, path)
            old = fresh if type(fresh) is tuple and len(fresh) == len(items) else ()
            return tuple(self.restore(old[k] if old else _ABSENT, v, f"{path}[{k}]") for k, v in enumerate(items))
        if "dict" in node:
            self._check_container(fresh, dict, path)
            out = fresh if type(fresh) is dict and self._claim(fresh) else {}
            self._remember(node, out)
            items = node["dict"]
            if type(items) is not list or not all(type(kv) is list and len(kv) == 2 for kv in items):
                raise _Mismatch(f"{path}: malformed dict")
            old = dict(out)
            new = {}
            for knode, vnode in items:
                k = self.restore(_ABSENT, knode, f"{path} key")
                try:
                    hash(k)
                except TypeError:
                    raise _Mismatch(f"{path}: malformed dict key") from None
                new[k] = self.restore(old.get(k, _ABSENT), vnode, f"{path}[{k!r}]")
            out.clear()
            out.update(new)
            return out
        if "slice" in node:
            v = node["slice"]
            if type(v) is not list or len(v) != 3 or not all(x is None or type(x) is int for x in v):
                raise _Mismatch(f"{path}: malformed slice")
            return slice(*v)
        if "rng" in node:
            if not isinstance(fresh, np.random.Generator) or type(fresh.bit_generator).__name__ != node["rng"]:
                raise _Mismatch(f"{path}: a {node['rng']} random generator where a fresh build has "
                                f"{type(fresh).__name__}")
            self._remember(node, fresh)
            state = self.restore(_ABSENT, node.get("state"), f"{path}.bit_generator.state")
            try:
                fresh.bit_generator.state = state
            except Exception as exc:  # noqa: BLE001 - NumPy validates the state
                raise _Mismatch(f"{path}: invalid random generator state ({exc})") from None
            return fresh
        if "scene" in node:
            if node["scene"] != self.ck.scene_hash or not isinstance(fresh, Scene) or \
                    scene_hash(fresh) != self.ck.scene_hash:
                raise _Mismatch(f"{path}: the state was saved for another scene")
            self._remember(node, fresh)
            return fresh
        if "pairs" in node:
            return self._pairs(node, path)
        if "method" in node:
            if not isinstance(fresh, types.MethodType) or fresh.__func__.__name__ != node["method"]:
                raise _Mismatch(f"{path}: a bound method {node['method']!r} where a fresh build has "
                                f"{getattr(fresh, '__name__', type(fresh).__name__)!r}")
            owner = self.restore(fresh.__self__, node.get("self"), f"{path}.__self__")
            return types.MethodType(fresh.__func__, owner)
        if "code" in node:
            name = getattr(fresh, "__qualname__", getattr(fresh, "__name__", None))
            if not isinstance(fresh, _CODE) or name != node["code"]:
                raise _Mismatch(f"{path}: {node['code']!r} where a fresh build has {name!r}")
            return fresh
        if "object" in node:
            return self._object(fresh, node, path)
        raise _Mismatch(f"{path}: malformed value")

    @staticmethod
    def _check_container(fresh, kind, path):
        if fresh is not None and fresh is not _ABSENT and type(fresh) is not kind:
            raise _Mismatch(f"{path}: a {kind.__name__} where a fresh build has a {type(fresh).__name__}")

    def _pairs(self, node, path):
        v = node["pairs"]
        if type(v) is not list or len(v) != 3:
            raise _Mismatch(f"{path}: malformed pair list")
        i = self.restore(_ABSENT, v[0], f"{path}.i")
        j = self.restore(_ABSENT, v[1], f"{path}.j")
        wrap = self.restore(_ABSENT, v[2], f"{path}.wrap_x")
        ok = all(isinstance(a, np.ndarray) and a.ndim == 1 and a.dtype == np.intp for a in (i, j))
        ok = ok and len(i) == len(j) and (not len(i) or (i.min() >= 0 and j.min() >= 0))
        if ok and isinstance(wrap, np.ndarray):
            ok = wrap.ndim == 1 and wrap.dtype.kind == "i" and (not len(wrap) or
                                                                  (wrap.min() >= 0 and wrap.max() < len(i)))
        elif ok:
            ok = wrap is None or isinstance(wrap, slice)
        if not ok:
            raise _Mismatch(f"{path}: malformed pair list")
        p = self.pairs(i, j, wrap_x=wrap)
        self._remember(node, p)
        return p

    def _object(self, fresh, node, path):
        name, state = node["object"], node.get("state")
        name = MOVED.get(name, name) if isinstance(name, str) else name
        if fresh is None or fresh is _ABSENT or _type_name(type(fresh)) != name:
            have = "nothing" if fresh is None or fresh is _ABSENT else f"a {_type_name(type(fresh))}"
            raise _Mismatch(f"{path}: a {name} where a fresh build has {have}")
        if not self._claim(fresh):
            raise _Mismatch(f"{path}: two saved objects for one object of a fresh build")
        if type(state) is not list or not all(type(kv) is list and len(kv) == 2 and type(kv[0]) is str
                                              for kv in state):
            raise _Mismatch(f"{path}: malformed object")
        self._remember(node, fresh)
        cls, d = type(fresh), vars(fresh)
        skip = _transient(cls)
        saved = [k for k, _ in state]
        added = _declared(cls, "checkpoint_added")
        missing = [k for k in d if k not in skip and k not in saved and k not in added]
        if missing:
            raise _Mismatch(f"{path}: the checkpoint lacks attribute(s) {', '.join(missing)} of a fresh "
                            f"{cls.__name__}")
        derived = _derived(cls)
        new = {}
        for k, v in state:
            if k in new or k in skip or k.startswith("__") or (k not in d and hasattr(cls, k)):
                raise _Mismatch(f"{path}: unexpected attribute {k!r} of {cls.__name__}")
            if k in derived and k in d:   # from the scene, not state: must equal the fresh build's
                want = fingerprint(d[k])
                got = self.restore(d[k], v, f"{path}.{k}")
                if fingerprint(got) != want:
                    raise _Derived(f"{path}.{k} is {_short(got)} in the checkpoint where the scene builds "
                                   f"{_short(d[k]) if fingerprint(d[k]) == want else 'another value'}")
                new[k] = got
                continue
            new[k] = self.restore(d.get(k, _ABSENT), v, f"{path}.{k}")
        d.update(new)                   # through __dict__: frozen dataclasses too
        for k in skip:
            if k in d:
                d[k] = None
        return fresh


def restore(ck: Checkpoint, fresh_root):
    """Lay the state saved in ``ck`` onto ``fresh_root`` (built from ``ck.scene`` as a new run is)
    in place and return it; :class:`CheckpointError` if the structures differ."""
    r = _Restorer(ck)
    try:
        out = r.restore(fresh_root, ck.meta.get("tree"), "run")
    except _Derived as exc:
        raise CheckpointError(ck.path, f"a value derived from its scene differs from what the scene builds "
                              f"({exc}): edited, or written by another version of refsim or of a plugin; "
                              f"refused (start the run again)") from None
    except _Mismatch as exc:
        raise CheckpointError(ck.path, f"does not match the run its scene builds ({exc}); it was written "
                              f"by another version of refsim or of a plugin, or edited") from None
    except Exception as exc:  # noqa: BLE001 - whatever the data, a clean refusal
        raise CheckpointError(ck.path, f"malformed state ({type(exc).__name__}: {exc})") from None
    if r.arrays:
        raise CheckpointError(ck.path, f"{len(r.arrays)} array(s) of the file belong to no saved value")
    if out is not fresh_root:
        raise CheckpointError(ck.path, "malformed state (the saved run is not an object)")
    return out
