"""The SPH equilibration of section 4, and its on-disk cache.

The weakly compressible SPH fluid must fill the channel completely, but the square lattice
that :func:`refsim.channel.build_channel` lays around randomly placed disks leaves thin voids
next to them.  The paper's remedy, implemented by :func:`equilibrate`:

1. *compress*: the equilibrium density of (19) is multiplied by 0.8 (``rho0 = 0.8 rho_nom``,
   ``rho_nom = m / a0^2``), so the whole fluid is at a pressure of about ``0.54 K`` and
   expands into every void;
2. *release*: ``rho0`` is raised slowly (linearly in time over ``RAMP`` sound-crossing times
   of the smoothing length) until the mean fluid pressure has come down to ``0.01 K``
   (``K = gamma B`` the bulk modulus);
3. *settle*: ``rho0`` is then fixed at the value that gives exactly ``0.01 K`` for the
   current densities (closed form, :func:`refsim_sph.params.rho0_for_pressure`), the system
   relaxes for ``HOLD`` more crossing times, and ``rho0`` is set once more the same way.

Fluid and disks move by the equations of motion (17)-(20), (14), (15) without body force,
with a strong velocity damping ``v <- v exp(-dt / tau_d)``, ``tau_d = DAMP h / v_s`` (a
quasi-static, overdamped path: the result is a mechanically balanced configuration, not a
dynamical state).  Velocities are zero at the end; the method then sets the flow profile.

The equilibrated positions, body poses and ``rho0`` are cached in
``$REFSIM_CACHE/sph`` (default ``~/.cache/refsim/sph``; ``REFSIM_CACHE=off`` disables the cache),
one ``.npz`` per configuration, written atomically and keyed by a hash of everything that
determines it: N, c, seed, radius and density ratios, explicit proppant centres, the model
parameters and options, the schedule constants and the refsim version.

An entry is trusted only after it is verified (:func:`load_entry`): it is read with
``allow_pickle=False`` and must hold exactly the arrays ``x``, ``pos``, ``angle`` (float64, of the
shapes of the channel being built), ``info`` and ``meta``, whose key is the file's and whose
SHA-256 content hash (of the arrays and ``info``, computed when the entry was written) matches.
Anything else (an edited, truncated, foreign or old-format entry) is ignored: the configuration is
equilibrated again and the entry overwritten.  The cache is bounded: after each write the least
recently used entries (a hit refreshes an entry's modification time) are evicted beyond
:data:`CACHE_MAX_ENTRIES` entries or :data:`CACHE_MAX_BYTES` bytes, and temporary files older than an
hour (left by a killed write) are removed; nothing else in the folder is touched.
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import re
import time
from pathlib import Path

import numpy as np

from refsim.simulation import LeapFrog, Simulation
from refsim.state import FLUID
from refsim.storage import atomic_write_npz
from refsim.version import __version__

from .params import SKIN, rho0_for_pressure

#: bump when the procedure changes: old cache entries are then ignored
EQ_VERSION = 2
COMPRESSION = 0.8          # rho0 factor of step 1 (section 4)
COMPRESS = 20.0            # duration of step 1, in crossing times h / v_s
RAMP = 60.0                # duration of the linear release of rho0 (step 2), in crossing times
HOLD = 20.0                # duration of step 3, in crossing times
DAMP = 1.0                 # damping time tau_d, in crossing times
DT_FRACTION = 0.5          # equilibration step / dt_max (sound speed is ~2 v_s at 0.8 rho0)

#: layout of a cache entry (``meta["format"]``); entries of another layout are recomputed
ENTRY_FORMAT = 1
#: the cache keeps at most this many entries ...
CACHE_MAX_ENTRIES = 256
#: ... and at most this many bytes (an entry is ~0.7 MB at N = 4e4), evicting the least recently used
CACHE_MAX_BYTES = 512 * 2 ** 20
#: temporary files of a killed write older than this (seconds) are removed by the eviction
STALE_TEMP_SECONDS = 3600.0
_ENTRY = re.compile(r"^[0-9a-f]{24}\.npz$")
_TEMP = re.compile(r"^\.[0-9a-f]{24}\.npz\..+\.tmp$")         # refsim.storage.atomic_write's
_MEMBERS = {"x", "pos", "angle", "info", "meta"}


def cache_dir() -> Path | None:
    """Folder of the equilibration cache, or None if disabled (``REFSIM_CACHE=off``)."""
    env = os.environ.get("REFSIM_CACHE")
    if env is not None and env.strip().lower() in ("", "0", "off", "no", "false", "none"):
        return None
    base = Path(env).expanduser() if env else Path.home() / ".cache" / "refsim"
    return base / "sph"


def cache_key(scene, par, sph_options: dict, dt: float | None = None) -> str:
    """Hash of everything that determines the equilibrated configuration (``dt``: its step)."""
    keep = ("a", "m", "f", "a_cut", "B", "gamma", "eps_a2", "nu", "a_core", "f_core", "spline_cutoff",
            "p_target", "rho_nominal")
    d = dict(n=scene.n_particles, c=scene.concentration, seed=scene.seed, R=scene.radius_ratio,
             rho_p=scene.density_ratio, proppant=[list(map(float, p)) for p in scene.proppant or ()],
             par={k: float(getattr(par, k)) for k in keep}, opts={k: sph_options[k] for k in sorted(sph_options)},
             schedule=[EQ_VERSION, COMPRESSION, COMPRESS, RAMP, HOLD, DAMP, DT_FRACTION], version=__version__,
             dt=None if dt is None else repr(float(dt)))
    return hashlib.sha256(json.dumps(d, sort_keys=True, default=str).encode()).hexdigest()[:24]


def _mean_pressure(sph, state) -> float:
    return sph.fluid_pressure(state)


def equilibrate(ch, forces, par, dt: float, progress=None) -> dict:
    """Run the equilibration of section 4 on channel ``ch`` in place; return its statistics.

    Parameters
    ----------
    ch : refsim.channel.Channel
        Built channel (positions are changed in place, velocities end at zero).
    forces : list of ForceModel
        ``forces[0]`` is the :class:`~refsim_sph.force.SPHForce` (its ``rho0`` is changed).
    par : dict
        :func:`refsim_sph.params.sph_parameters`.
    dt : float
        Time step of the equilibration.
    """
    t0 = time.process_time()
    sph = forces[0]
    st, bodies = ch.state, ch.bodies
    st.v[:] = 0.0
    if bodies is not None:
        bodies.vel[:] = 0.0
        bodies.omega[:] = 0.0
        bodies.place(st, ch.box)
    sim = Simulation(st, ch.box, forces, LeapFrog(dt), bodies=bodies, body_force=0.0, skin=SKIN * par.a)
    sim.y_bounds, sim.overlap_tolerance = ch.y_bounds, 0.5 * par.a
    sim.speed_limit = 5.0 * par.v_s
    t_cross = par.a_cut / par.v_s
    damp = math.exp(-dt / (DAMP * t_cross))
    free = sim.free_idx
    fl = st.kind == FLUID
    p_target = par.p_target
    rho_nom = par.rho_nominal

    def step():
        sim.step()
        st.v[free] *= damp
        if bodies is not None:
            bodies.vel *= damp
            bodies.omega *= damp
            bodies.place(st, ch.box)

    sph.rho0 = COMPRESSION * rho_nom
    n_comp = int(math.ceil(COMPRESS * t_cross / dt))
    n_ramp = int(math.ceil(RAMP * t_cross / dt))
    n_hold = int(math.ceil(HOLD * t_cross / dt))
    for _ in range(n_comp):
        step()
    p_start = _mean_pressure(sph, st)
    # release: rho0 from 0.8 rho_nom towards the rho0 of p = 0.01 K for the current densities
    rho0_end = rho0_for_pressure(sph.rho[fl], sph.B, sph.gamma, p_target)
    rho0_start = sph.rho0
    ramp_steps = 0
    for k in range(n_ramp):
        sph.rho0 = rho0_start + (rho0_end - rho0_start) * (k + 1) / n_ramp
        step()
        ramp_steps += 1
        if _mean_pressure(sph, st) <= p_target:
            break
    sph.rho0 = rho0_for_pressure(sph.rho[fl], sph.B, sph.gamma, p_target)
    for _ in range(n_hold):
        step()
    sim.compute_forces()
    sph.rho0 = rho0_for_pressure(sph.rho[fl], sph.B, sph.gamma, p_target)
    sim.compute_forces()
    st.v[:] = 0.0
    if bodies is not None:
        bodies.vel[:] = 0.0
        bodies.omega[:] = 0.0
        bodies.place(st, ch.box)
    rr = sph.rho[fl] / sph.rho0
    n_steps = n_comp + ramp_steps + n_hold
    return dict(rho0=float(sph.rho0), eq_steps=int(n_steps), eq_time=float(n_steps * dt), eq_dt=float(dt),
                eq_cpu_seconds=float(time.process_time() - t0), eq_pressure_start=float(p_start),
                eq_pressure=float(_mean_pressure(sph, st)), eq_pressure_over_K=float(_mean_pressure(sph, st) /
                                                                                        sph.bulk_modulus()),
                eq_rho_min=float(rr.min()), eq_rho_max=float(rr.max()), eq_rho_std=float(rr.std()),
                eq_from_cache=False)


def entry_digest(key: str, x, pos, angle, info_text: str) -> str:
    """SHA-256 content hash of a cache entry: its key, the three arrays (dtype, shape, bytes) and
    the ``info`` JSON text."""
    h = hashlib.sha256(f"refsim-sph-equilibration|{ENTRY_FORMAT}|{key}|".encode())
    for a in (x, pos, angle):
        a = np.ascontiguousarray(a, dtype=np.float64)
        h.update(f"{a.shape}|".encode())
        h.update(a.tobytes())
    h.update(info_text.encode())
    return h.hexdigest()


def load_entry(path, key: str, x_shape, n_bodies: int):
    """The verified cache entry ``(x, pos, angle, info)`` at ``path`` for ``key``, or None when it is
    missing, unreadable, of another layout or key, of other shapes, or its content hash does not
    match (an edited or damaged entry).  Never unpickles anything."""
    try:
        with np.load(path, allow_pickle=False) as z:
            if set(z.files) != _MEMBERS:
                return None
            x, pos, ang = z["x"], z["pos"], z["angle"]
            info_text, meta_text = str(z["info"][()]), str(z["meta"][()])
        meta = json.loads(meta_text)
        if not (isinstance(meta, dict) and meta.get("format") == ENTRY_FORMAT and meta.get("key") == key):
            return None
        if any(a.dtype != np.float64 for a in (x, pos, ang)) or x.shape != tuple(x_shape) \
                or pos.shape != (n_bodies, 2) or ang.shape != (n_bodies,):
            return None
        if meta.get("digest") != entry_digest(key, x, pos, ang, info_text):
            return None
        info = json.loads(info_text)
        if not (isinstance(info, dict) and isinstance(info.get("rho0"), float) and math.isfinite(info["rho0"])
                and info["rho0"] > 0):
            return None
    except Exception:  # noqa: BLE001 - any unreadable entry is recomputed
        return None
    return x, pos, ang, info


def write_entry(path, key: str, x, pos, angle, info: dict) -> None:
    """Write a cache entry atomically, with its key and content hash, then evict old entries."""
    info_text = json.dumps(info)
    meta = {"format": ENTRY_FORMAT, "key": key, "digest": entry_digest(key, x, pos, angle, info_text)}
    atomic_write_npz(path, x=np.asarray(x, np.float64), pos=np.asarray(pos, np.float64),
                     angle=np.asarray(angle, np.float64), info=np.array(info_text), meta=np.array(json.dumps(meta)))
    evict(Path(path).parent, keep=Path(path).name)


def evict(folder, keep: str | None = None, max_entries: int | None = None, max_bytes: int | None = None) -> list:
    """Remove the least recently used entries of the cache ``folder`` beyond ``max_entries`` entries
    or ``max_bytes`` bytes (default :data:`CACHE_MAX_ENTRIES`, :data:`CACHE_MAX_BYTES`; the entry
    ``keep`` stays), and temporary files older than :data:`STALE_TEMP_SECONDS`.  Returns the removed
    paths.  Only files named like cache entries (``<24 hex digits>.npz``, ``.<entry>.*.tmp``) are touched."""
    max_entries = CACHE_MAX_ENTRIES if max_entries is None else max_entries
    max_bytes = CACHE_MAX_BYTES if max_bytes is None else max_bytes
    folder = Path(folder)
    removed, entries, now = [], [], time.time()
    try:
        listing = list(os.scandir(folder))
    except OSError:
        return removed
    for e in listing:
        try:
            if not e.is_file(follow_symlinks=False):
                continue
            st = e.stat(follow_symlinks=False)
        except OSError:
            continue
        if _ENTRY.match(e.name):
            entries.append((e.name == keep, st.st_mtime, st.st_size, e.path))
        elif _TEMP.match(e.name) and now - st.st_mtime > STALE_TEMP_SECONDS:
            entries.append((False, -1.0, 0, e.path))   # stale temp: always removed
    entries.sort(reverse=True)          # the kept entry first, then the most recently used
    total = count = 0
    for kept, mtime, size, p in entries:
        if kept or (mtime >= 0 and count < max_entries and total + size <= max_bytes):
            count += 1
            total += size
            continue
        try:
            os.unlink(p)
            removed.append(Path(p))
        except OSError:
            pass
    return removed


def equilibrated(ch, forces, par, scene, dt_max: float, sph_options: dict | None = None) -> dict:
    """Equilibrate ``ch`` (or load the verified cached result for this configuration); return statistics."""
    sph_options = dict(sph_options or {})
    folder = cache_dir()
    key = cache_key(scene, par, sph_options, DT_FRACTION * dt_max)
    path = folder / f"{key}.npz" if folder is not None else None
    st, bodies = ch.state, ch.bodies
    n_bodies = bodies.n if bodies is not None else 0
    entry = load_entry(path, key, st.x.shape, n_bodies) if path is not None and path.is_file() else None
    if entry is not None:
        x, pos, ang, info = entry
        st.x[:] = x
        st.v[:] = 0.0
        if bodies is not None:
            bodies.pos[:] = pos
            bodies.angle[:] = ang
            bodies.vel[:] = 0.0
            bodies.omega[:] = 0.0
            bodies.place(st, ch.box)
        forces[0].rho0 = info["rho0"]
        info["eq_from_cache"] = True
        info["eq_cache_file"] = str(path)
        try:
            os.utime(path)          # most recently used (eviction order)
        except OSError:
            pass
        return info
    info = equilibrate(ch, forces, par, DT_FRACTION * dt_max)
    if path is not None:
        try:
            write_entry(path, key, st.x, bodies.pos if bodies is not None else np.zeros((0, 2)),
                        bodies.angle if bodies is not None else np.zeros(0), info)
            info["eq_cache_file"] = str(path)
        except OSError:
            pass  # a read-only home must not stop a run
    return info
