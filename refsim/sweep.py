"""Sweeps over methods x concentrations x seeds x particle numbers x body forces (figures 6, 7).

Size: one module on purpose. It is the sweep folder's one format: its spec, its locks, the runs' sub-
folders, the workers that fill them and the reading back change together.

A sweep is a *spec* (the lists above plus the run options shared by every run), a folder
and an executor::

    DIR/sweep.json                         the spec (atomic; its key is "plan"); another spec is refused
    DIR/runs/<method>_c<c>_N<N>_g<g>_s<seed>/result.json, arrays.npz   one Result per run
    DIR/summary.csv                        one row per (method, c, N, g), atomic

A run is *done* when its folder holds a loadable ``result.json`` of the same scene (it is
written last and atomically by :meth:`refsim.Result.save`), so re-running the same sweep
after an interruption, even ``kill -9``, runs only what is missing; a run that had written a
checkpoint continues from it.  Results are read back from the files in spec order, so the
numbers do not depend on the executor or on the order in which runs finished.

The summary rows, their CSV and the fits are :mod:`refsim.summary`'s; this module plans the
runs (the *run list*), guards the folder and executes.
"""
from __future__ import annotations

import dataclasses
import itertools
import json
import math
import os
import shlex
import shutil
import signal
import sys
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from pathlib import Path

import numpy as np

from . import api
from .checkpoint import read as read_checkpoint
from .result import Result
from .runner import CHECKPOINT, Progress
from .scene import SceneError, saved_scene
from .storage import (
    RUN_FILES,
    as_path,
    atomic_write_json,
    folder_lock,
    read_json,
    remove_temp_files,
    writable_folder,
)
from .summary import fits, summary_rows, write_csv
from .version import __version__

SWEEP_FILE, SUMMARY_FILE, RUNS_DIR = "sweep.json", "summary.csv", "runs"
#: Scene fields a sweep passes through unchanged to every run.
RUN_FIELDS = ("steps", "time", "until_steady", "rtol", "max_time", "init", "dt_factor", "viscosity_model",
              "start_mu_rel", "carrier", "behavior_index", "consistency", "n_layers", "transient")


class SweepError(RuntimeError):
    """Some runs of a sweep failed; the others are saved and the summary holds what finished."""


class RunFailed(RuntimeError):
    """One run of a sweep failed (a picklable stand-in for any exception raised in a worker)."""


# --------------------------------------------------------------------------- the spec
def _as_list(name, values, conv, what):
    if values is None or isinstance(values, (str, int, float)):
        values = [values]
    try:
        size = str(len(values))
    except TypeError:                          # an iterator: at most one value past the bound is taken
        try:
            values = list(itertools.islice(values, MAX_LIST + 1))
        except TypeError:
            raise SceneError(name, values, what) from None
        size = f"more than {MAX_LIST}"
    if len(values) > MAX_LIST:                 # bounded before a value is converted
        raise SceneError(name, f"a list of {size} values", f"{what}; at most {MAX_LIST} values")
    try:
        out = [conv(v) for v in values]
    except (TypeError, ValueError):
        raise SceneError(name, values, what) from None
    if not out:
        raise SceneError(name, values, what)
    return out


def _int(v):
    """An integer from an int, an integral float (exactly: at most 2^53), or its text ("7", "1e3");
    a number a float cannot hold exactly (a seed above 2^53 given as a float) is refused, never rounded."""
    if isinstance(v, (bool, np.bool_)):
        raise ValueError(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, str):
        try:
            return int(v.strip())
        except ValueError:
            pass
    f = float(v)
    if not f.is_integer() or abs(f) > 2 ** 53:
        raise ValueError(v)
    return int(f)


def parse_list(text: str, conv=float, name="list", example="0,0.1,0.2"):
    """``"0,0.1,0.2"`` -> ``[0.0, 0.1, 0.2]``; a bad item raises :class:`SceneError` naming ``name``."""
    items = [t.strip() for t in str(text).split(",")]
    try:
        if any(not t for t in items):
            raise ValueError(text)
        return [conv(t) for t in items]
    except ValueError:
        raise SceneError(name, text, f"a comma-separated list, e.g. {example}") from None


#: seconds a local worker gets after Ctrl-C to write its run's checkpoint (a chunk of <= 200 steps)
INTERRUPT_GRACE = 8.0
#: seeds of one sweep at most (1e12 allocated until MemoryError, 3e7 validated for minutes)
MAX_SEEDS = 10_000
#: values of one list of a sweep (seeds, concentrations, ...) at most, and runs of a sweep at most
MAX_LIST, MAX_RUNS = MAX_SEEDS, 100_000


def run_key(method, c, n, g, seed) -> str:
    """Folder name of one run: ``<method>_c<c>_N<N>_g<g>_s<seed>`` (``gdef``: the method's default)."""
    return f"{method}_c{c:g}_N{n}_g{'def' if g is None else format(g, 'g')}_s{seed}"


def define_sweep(methods, concentrations, seeds, *, particles=(2500,), body_forces=(None,), seed_start=0,
              notes=None, **fields) -> dict:
    """Validate a sweep and return its spec (a JSON-able dict).  Raises :class:`SceneError`.

    ``seeds`` is a count K (seeds ``seed_start .. seed_start + K - 1``) or a list of seeds;
    ``fields`` are Scene fields shared by every run (``rtol=``, ``max_time=``, ...).
    c = 0 is added when missing (the reference of mu_rel); ``notes`` (a list) is told so.
    """
    if isinstance(seeds, (float, np.floating, str, bool, np.bool_)):   # 2.0: two seeds, or the seed 2?
        raise SceneError("seeds", seeds, "a number of seeds K (an int), or a list of integer seeds")
    methods = _as_list("method", methods, str, "method names, e.g. pd,sph")
    conc = _as_list("concentrations", concentrations, float, "numbers, e.g. 0,0.1,0.2")
    if isinstance(seeds, (int, np.integer)) and not isinstance(seeds, bool):
        if not 1 <= seeds <= MAX_SEEDS:
            raise SceneError("seeds", seeds, f"a number of seeds K, 1 <= K <= {MAX_SEEDS}")
        if not (isinstance(seed_start, int) and seed_start >= 0):
            raise SceneError("seed_start", seed_start, "an integer >= 0")
        seeds = list(range(seed_start, seed_start + int(seeds)))
    seeds = _as_list("seeds", seeds, _int, "a number of seeds K >= 1, or a list of integer seeds")
    particles = _as_list("particles", particles, _int, "integer particle numbers, e.g. 900,1800")
    body_forces = _as_list("body_forces", body_forces, lambda g: None if g is None else float(g),
                           "numbers, e.g. 1e-4,2e-4,4e-4")
    for name, vals in (("method", methods), ("concentrations", conc), ("seeds", seeds),
                       ("particles", particles), ("body_forces", body_forces)):
        if len(set(vals)) != len(vals):
            raise SceneError(name, vals, "each value once")
    total = len(methods) * (len(conc) + (0.0 not in conc)) * len(seeds) * len(particles) * len(body_forces)
    if total > MAX_RUNS:
        raise SceneError("seeds", f"{total} runs", f"a sweep of at most {MAX_RUNS} runs (methods x concentrations "
                         "x seeds x particles x body forces)")
    if 0.0 not in conc:
        conc.append(0.0)
        if notes is not None:
            notes.append("added c = 0, the reference of the relative viscosity")
    unknown = set(fields) - set(RUN_FIELDS)
    if unknown:
        raise SceneError(sorted(unknown)[0], fields[sorted(unknown)[0]],
                         f"a field a sweep passes to every run: {', '.join(RUN_FIELDS)}")
    fields = {k: v for k, v in sorted(fields.items()) if v is not None and v is not False}
    spec = {"methods": methods, "concentrations": sorted(conc), "seeds": seeds, "particles": particles,
            "body_forces": body_forces, "fields": fields}
    keys = set()
    for scene in sweep_scenes(spec, validate=True):
        key = run_key(scene["method"], scene["concentration"], scene["n_particles"], scene["body_force"],
                      scene["seed"])
        if key in keys:
            raise SceneError("concentrations", conc, "values that differ in their 6 significant digits")
        keys.add(key)
    return json.loads(json.dumps(spec))


def sweep_scenes(spec, validate=False):
    """Scene dicts of every run, in spec order (method, N, body force, c, seed)."""
    for m, n, g, c, s in itertools.product(spec["methods"], spec["particles"], spec["body_forces"],
                                           spec["concentrations"], spec["seeds"]):
        kw = dict(method=m, concentration=c, n_particles=n, seed=s, body_force=g, **spec["fields"])
        yield api.make_scene(**kw).to_dict() if validate else kw


def _scene_dict(kw) -> dict:
    return json.loads(json.dumps(api.make_scene(**kw).to_dict()))


def _sweep_difference(old, new) -> str:
    diff = [f"{k} {old.get(k)!r} there, {new.get(k)!r} asked" for k in new if old.get(k) != new.get(k)]
    return "; ".join(diff) or "a different spec"


def sweep_grows(old: dict, new: dict) -> bool:
    """True if ``new`` holds every run of ``old`` with the same run fields (more seeds, concentrations,
    particle numbers, body forces or methods): the sweep then grows in place, its runs kept."""
    if old.get("fields") != new.get("fields"):
        return False
    return all({json.dumps(v) for v in old.get(k, [])} <= {json.dumps(v) for v in new.get(k, [])}
               for k in ("methods", "concentrations", "seeds", "particles", "body_forces"))


def check_folder(out, spec, overwrite=False) -> None:
    """Refuse a folder that holds another spec (unless ``overwrite``) or non-sweep files; a spec that
    only adds runs to the one there (:func:`sweep_grows`) is accepted."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise SceneError("out", str(out), "a folder (a file of that name exists)")
    if not out.exists() or overwrite:
        return
    pf = out / SWEEP_FILE
    if not pf.exists():
        if any(out.iterdir()):
            raise SceneError("out", str(out), "a new or empty folder, or a sweep folder (holding sweep.json)")
        return
    try:
        old = read_sweep(out)
    except SceneError:
        raise SceneError("out", str(out), f"a sweep folder with a readable {SWEEP_FILE} (or --overwrite)") from None
    if old != spec and not sweep_grows(old, spec):
        raise SceneError("out", str(out), "a folder of the same sweep spec, or of one it extends ("
                         + _sweep_difference(old, spec) + "); use --overwrite to replace it, or choose another --out")


# --------------------------------------------------------------------------- one run
def load_done(folder, scene: dict):
    """The saved :class:`refsim.Result` in ``folder`` if it is whole and of ``scene``, else None."""
    return _load_done(folder, scene)[0]


def _load_done(folder, scene: dict):
    """``(Result or None, why)``: :func:`load_done` and, for a run folder holding a ``result.json``
    that is not used, why (None when there is simply no result yet)."""
    folder = Path(folder)
    if folder.is_symlink():
        return None, "a symbolic link, not a run folder of the sweep"
    try:
        res = Result.load(folder)
    except Exception as exc:  # missing, truncated, unreadable: not done  # noqa: BLE001
        there = (folder / "result.json").exists() or (folder / "result.json").is_symlink()
        return None, (f"unreadable ({type(exc).__name__}: {exc})" if there else None)
    try:
        same = isinstance(res.scene, dict) and saved_scene(res.scene) == saved_scene(scene)
    except (TypeError, ValueError, RecursionError):     # a scene of the wrong shape
        same = False
    if not same:
        return None, "a result of another scene"
    return res, None


def check_run_folder(folder) -> None:
    """Before any work: the place of a run of the sweep that is still to do must be missing or a real
    folder, since the run deletes and rewrites it.  A file or a symbolic link there (to a folder that
    is not the sweep's to delete) would fail that run on every re-run: refused (:class:`SceneError`,
    exit 2) with the path to delete."""
    folder = Path(folder)
    if folder.is_symlink() or (folder.exists() and not folder.is_dir()):
        what = f"a symbolic link to {os.readlink(folder)}" if folder.is_symlink() else "a file"
        raise SceneError("out", str(folder.parent.parent), f"a sweep folder whose {RUNS_DIR}/{folder.name} is a run "
                         f"folder of the sweep, not {what}: delete it (rm {shlex.quote(str(folder))}) and run the "
                         "same command again")


def check_runs_folder(out, writing=False) -> None:
    """Before any work: ``out/runs`` must be missing or a real folder.  A symbolic link (or a file) there
    would make the sweep write its runs into, and delete run folders from, a place that is not the
    sweep's: refused (:class:`SceneError`, exit 2) with the path to delete.  ``writing``: the sweep will
    write ``sweep.json`` and ``summary.csv``, so neither may be a folder."""
    if writing:
        for name in (SWEEP_FILE, SUMMARY_FILE):
            p = Path(out) / name
            if p.is_dir() and not p.is_symlink():
                raise SceneError("out", str(out), f"a sweep folder whose {name} is a file, not a folder: delete it "
                                 f"(rm -r {shlex.quote(str(p))}) and run the same command again")
    runs = Path(out) / RUNS_DIR
    if runs.is_symlink() or (runs.exists() and not runs.is_dir()):
        what = f"a symbolic link to {os.readlink(runs)}" if runs.is_symlink() else "a file"
        raise SceneError("out", str(out), f"a sweep folder whose {RUNS_DIR} is a folder of the sweep, not {what}: "
                         f"delete it (rm {shlex.quote(str(runs))}) and run the same command again")


#: seconds between the progress lines of a running run of a sweep (``progress=True``), on stderr
RUN_PROGRESS_EVERY = 60.0


def run_one(kw: dict, folder: str, progress_every=None):
    """Run one scene into ``folder`` (continuing its checkpoint if it holds one of this scene).

    Executed in a worker (process, thread or Dask worker); returns the :class:`refsim.Result`
    so the sweep can also save it where workers do not share the sweep's file system.
    ``progress_every``: seconds between lines ``<run>: <Run.progress_text>`` on the worker's
    stderr while the run goes on (None: none; the sweep reports the finished run itself).
    """
    try:
        return _run_one(kw, Path(folder), _run_progress(Path(folder).name, progress_every))
    except Exception as exc:  # e.g. DivergenceError, whose pickle a process pool cannot send back
        raise RunFailed(f"{type(exc).__name__}: {exc}") from None


def _run_progress(key, every):
    """``progress(run)`` printing ``key: run.progress_text()`` every ``every`` s, first after
    ``every`` s (a short run says nothing until the sweep reports it done); None for ``every`` None."""
    if every is None:
        return None
    last = [time.monotonic()]

    def show(run):
        now = time.monotonic()
        if run.done or now - last[0] < every:
            return
        last[0] = now
        try:
            print(f"{key}: {run.progress_text()}", file=sys.stderr, flush=True)
        except (BrokenPipeError, ValueError):  # a closed stream: the run goes on
            pass
    return show


def _run_one(kw, folder, progress=None):
    ck = folder / CHECKPOINT
    if ck.exists():
        try:
            same = json.loads(json.dumps(read_checkpoint(ck).scene.to_dict())) == _scene_dict(kw)
        except Exception:  # unreadable checkpoint: start afresh
            same = False
        if same:
            remove_temp_files(folder, RUN_FILES)  # left by a write that was killed
            return api.resume(folder, progress=progress)
    if folder.exists():
        shutil.rmtree(folder)  # a half-written run is never reused
    return api.run(out=folder, progress=progress, **kw)


def _die_with_parent():
    """Worker initializer: a worker dies with the sweep (Linux), so ``kill -9`` leaves no orphans, and
    ignores SIGINT outside a run's loop.  Ctrl-C reaches the whole process group; a worker that is
    idle or still building its scene would otherwise die of it at once and break the pool, leaving the
    sweep to wait on a broken pool.  The stop is the sweep's to coordinate (:meth:`_Executor.interrupt`):
    a running run's loop catches SIGINT itself (:class:`refsim.runner._Signals`) and checkpoints, and
    a worker that is not in one is killed after the grace period."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        import ctypes
        ctypes.CDLL(None).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


class _Executor:
    """The executor of a sweep: a given one, a Dask client's, or a local process pool."""

    def __init__(self, workers=None, scheduler=None, executor=None, n_tasks=1):
        self.client = None
        if executor is not None:
            self.ex, self.own = executor, False
            return
        self.own = True
        if scheduler is not None:
            try:
                from distributed import Client
            except ImportError:
                raise SceneError("scheduler", scheduler, "dask.distributed installed "
                                 "(pip install 'refsim[dask]' or 'dask[distributed]')") from None
            try:
                self.client = Client(scheduler, timeout="10s")
            except (OSError, TimeoutError, ValueError) as exc:
                raise SceneError("scheduler", scheduler, f"the address of a running Dask scheduler ({exc})") from None
            self.ex = self.client.get_executor(pure=False)
        else:
            n = min(workers or os.cpu_count() or 1, max(n_tasks, 1))
            from . import runner  # noqa: F401  (imports SciPy once here; forked workers inherit it)
            self.ex = ProcessPoolExecutor(max_workers=n, initializer=_die_with_parent)

    def interrupt(self):
        """Ctrl-C or SIGTERM: dispatch nothing more, ask the local workers' running runs to stop (each
        writes a checkpoint after its current step, :class:`refsim.runner.RunInterrupted`), and
        wait for them; a Dask cluster's tasks are cancelled."""
        if self.own and self.client is None:
            procs = list(getattr(self.ex, "_processes", {}) .values())
            self.ex.shutdown(wait=False, cancel_futures=True)
            for p in procs:
                try:
                    os.kill(p.pid, signal.SIGINT)
                except (OSError, AttributeError):
                    pass
            deadline = time.monotonic() + INTERRUPT_GRACE
            for p in procs:
                p.join(timeout=max(0.1, deadline - time.monotonic()))
            for p in procs:          # an idle worker the pool left waiting: its runs are safe on disk
                if p.is_alive():
                    p.kill()
                    p.join(timeout=5)
        else:
            self.close(cancel=True)

    def close(self, cancel=False):
        if self.own and self.client is None:
            self.ex.shutdown(wait=not cancel, cancel_futures=cancel)
        elif self.own:
            self.ex.shutdown(wait=not cancel)
        if self.client is not None:
            self.client.close()


# --------------------------------------------------------------------------- the sweep
def sweep(methods, concentrations, seeds, *, out, particles=(2500,), body_forces=(None,), seed_start=0,
          workers=None, scheduler=None, executor=None, overwrite=False, progress=True, **fields):
    """Run every missing run of a sweep into ``out`` and return the summary rows (also in summary.csv).

    Parameters
    ----------
    methods : str or list of str
    concentrations : list of float
        Proppant area fractions c of eq. (29); c = 0 is added if missing.
    seeds : int or list of int
        K seeds ``seed_start .. seed_start + K - 1``, or explicit seeds.
    out : path
        The sweep folder.
    particles, body_forces : lists
        Particle numbers N and body forces g (None: the method's default (31)/(32)).
    workers : int, optional
        Local worker processes (default: the number of CPUs).
    scheduler : str, optional
        Address of a Dask scheduler (needs ``dask[distributed]``); workers must see ``out``
        on a shared file system to checkpoint there (results are saved by the sweep anyway).
    executor : concurrent.futures.Executor, optional
        Any executor (not shut down here); overrides ``workers`` and ``scheduler``.
    overwrite : bool
        Discard a sweep of another spec (its runs too) in ``out``.
    progress : bool or callable
        True: one line per finished run on stderr, and every :data:`RUN_PROGRESS_EVERY` s a line from
        each running run (where it is, what its stopping rule waits for, an ETA); a callable gets
        ``(done, total, key, result_or_exc)`` per finished run.
    **fields
        Run options shared by every run: ``steps``, ``time``, ``until_steady``, ``rtol``,
        ``max_time``, ``init``, ``dt_factor``, ``viscosity_model``, ``start_mu_rel``, ``carrier``,
        ``behavior_index``, ``consistency``, ``n_layers``, ``transient``.

    Raises
    ------
    SceneError
        bad input or a folder of another spec, before any folder is created or run started.
    SweepError
        some runs failed (the others are saved and summarised).
    """
    notes: list = []
    spec = define_sweep(methods, concentrations, seeds, particles=particles, body_forces=body_forces,
                     seed_start=seed_start, notes=notes, **fields)
    out = as_path(out, "out")
    check_folder(out, spec, overwrite)
    check_runs_folder(out, writing=True)
    say = _printer(progress)
    for n in notes:
        say(f"note: {n}")
    tasks = [(run_key(kw["method"], kw["concentration"], kw["n_particles"], kw["body_force"], kw["seed"]), kw)
             for kw in sweep_scenes(spec)]
    fresh = overwrite and (out / SWEEP_FILE).exists()
    todo = [(k, kw) for k, kw in tasks if fresh or load_done(out / RUNS_DIR / k, _scene_dict(kw)) is None]
    if not fresh:
        for k, _ in todo:
            check_run_folder(out / RUNS_DIR / k)
    ex = _Executor(workers, scheduler, executor, len(todo)) if todo else None
    try:
        writable_folder(out)              # created and probed before any run starts
        with folder_lock(out, "sweep"):     # two sweeps never run in one folder at once
            remove_temp_files(out, (SWEEP_FILE, SUMMARY_FILE))  # left by a sweep killed while writing
            if fresh:
                shutil.rmtree(out / RUNS_DIR, ignore_errors=True)
                (out / SUMMARY_FILE).unlink(missing_ok=True)
            atomic_write_json(out / SWEEP_FILE, {"plan": spec, "runs": len(tasks), "refsim_version": __version__})
            say(f"sweep {out}: {len(tasks)} runs, {len(tasks) - len(todo)} already done, {len(todo)} to run")
            failed = _run_all(ex, todo, out, len(tasks), progress) if todo else []
            rows = summarize(out, say)
    except KeyboardInterrupt:
        if ex is not None:
            ex.interrupt()
        try:
            summarize(out)           # what is done, so far
            say(f"interrupted: the summary of the finished runs is in {out / SUMMARY_FILE}; the same command "
                "continues the sweep (stopped runs resume from their checkpoints)")
        except Exception:  # noqa: BLE001 - the interrupt is what the user must see
            pass
        raise
    except BaseException:
        if ex is not None:
            ex.close(cancel=True)
        raise
    if ex is not None:
        ex.close()
    if failed:
        raise SweepError(f"{len(failed)} of {len(tasks)} runs failed (the summary holds the others): "
                         + "; ".join(f"{k}: {m}" for k, m in failed))
    return rows


def _run_all(ex, todo, out, total, progress) -> list:
    """Submit ``todo`` to the executor, save/report each run as it finishes; return the failures."""
    t0, done, failed = time.monotonic(), total - len(todo), []
    # longest first (largest N, runs with proppant before c = 0), so the workers finish together;
    # results are read back in spec order, so the order of submission changes no number
    todo = sorted(todo, key=lambda t: (-t[1]["n_particles"], t[1]["concentration"] <= 0))
    every = RUN_PROGRESS_EVERY if progress is True else None
    printer = Progress("sweep", total, quiet=progress is not True, unit="runs", start=done)
    futures = {ex.ex.submit(run_one, kw, str(out / RUNS_DIR / k), every): (k, kw) for k, kw in todo}
    pending = set(futures)
    while pending:
        finished, pending = wait(pending, return_when=FIRST_COMPLETED)
        for fut in finished:
            key, kw = futures[fut]
            done += 1
            try:
                res = fut.result()
                if load_done(out / RUNS_DIR / key, _scene_dict(kw)) is None:  # a worker without our file system
                    res.save(out / RUNS_DIR / key)
            except Exception as exc:  # a diverged or broken run: keep going, report at the end
                res = exc
                failed.append((key, str(exc) if isinstance(exc, RunFailed) else f"{type(exc).__name__}: {exc}"))
            if callable(progress):
                progress(done, total, key, res)
            elif isinstance(res, Exception):
                printer.event(done, f"{key}: FAILED {failed[-1][1]}")
            else:
                printer.event(done, f"{key}: mu_eff = {res.mu_eff:.6g} +- {res.mu_eff_stderr:.2g}, "
                              f"v_av = {res.v_av:.5g}, {res.wall_seconds:.1f} s (sweep {time.monotonic() - t0:.0f} s)")
    return failed


def _printer(progress):
    if progress is True:
        return lambda msg: print(msg, file=sys.stderr, flush=True)
    return lambda msg: None


# --------------------------------------------------------------------------- reading back
#: the lists of a sweep's spec (:func:`define_sweep`), besides its ``fields``
SPEC_LISTS = ("methods", "concentrations", "seeds", "particles", "body_forces")


def read_sweep(out) -> dict:
    """The spec in ``out/sweep.json``, checked as :func:`define_sweep` checks a new one: a missing,
    unreadable or malformed file (another shape, missing keys, wrong types, a value no run may
    have) is a :class:`SceneError` (exit 2) saying what is wrong."""
    path = Path(out) / SWEEP_FILE
    try:
        spec = read_json(path)["plan"]
    except (OSError, ValueError, KeyError, TypeError, IndexError) as exc:
        why = f": {exc}" if isinstance(exc, (OSError, ValueError)) and not isinstance(exc, FileNotFoundError) else ""
        raise SceneError("sweep folder", str(out), f"a folder holding a readable sweep ({SWEEP_FILE}{why})") from None
    try:
        if not isinstance(spec, dict) or not isinstance(spec.get("fields"), dict) or \
                not all(isinstance(spec.get(k), list) for k in SPEC_LISTS) or set(spec["fields"]) - set(RUN_FIELDS):
            raise SceneError("plan", type(spec).__name__, f"a table of the lists {', '.join(SPEC_LISTS)} "
                             "and the table fields")
        define_sweep(spec["methods"], spec["concentrations"], spec["seeds"], particles=spec["particles"],
                     body_forces=spec["body_forces"], **spec["fields"])
    except SceneError as exc:
        raise SceneError("sweep folder", str(out), f"a folder holding a well-formed {SWEEP_FILE} ({path}: {exc})") from None
    return spec


#: the largest effective viscosity a result may report (reduced units; the paper's are ~0.4 to ~10)
MAX_MU_EFF = 1e6


def kind_problem(res):
    """Why a field of the result ``res`` is of the wrong kind (a text), or None: every number a number or
    null, every table (``parameters``, ``profile``, ...) a table."""
    for f in dataclasses.fields(res):
        v = getattr(res, f.name, None)
        if f.type in ("float", "int") and not (v is None or (isinstance(v, (int, float)) and not isinstance(v, bool))):
            return f"{f.name} = {_short_repr(v)} (a number expected)"
        if f.type == "dict" and not isinstance(v, dict):
            return f"{f.name} = {_short_repr(v)} (a table expected)"
    return None


def physical_problem(res):
    """Why the result ``res`` cannot be a physical run (a text), or None: its fields of the right kind
    (:func:`kind_problem`); ``mu_eff``, ``v_av``, ``f_p`` and the channel width finite numbers > 0,
    ``mu_eff`` at most :data:`MAX_MU_EFF`, and ``mu_eff`` the (12) of the others, ``f_p w^2 / (12 v_av)``,
    to 1e-9 (what every refsim run writes)."""
    kind = kind_problem(res)
    if kind is not None:
        return kind
    vals = {}
    for k in ("mu_eff", "v_av", "f_p", "channel_width"):
        v = getattr(res, k, None)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
            return f"{k} = {v!r} (a finite number > 0 expected)"
        vals[k] = float(v)
    if vals["mu_eff"] > MAX_MU_EFF:
        return f"mu_eff = {vals['mu_eff']!r} (at most {MAX_MU_EFF:g} expected)"
    w = vals["channel_width"]
    want = vals["f_p"] * w * w / (12.0 * vals["v_av"])     # products overflow to inf (a power would raise)
    if not math.isfinite(want) or abs(vals["mu_eff"] - want) > 1e-9 * want:
        return f"mu_eff = {vals['mu_eff']!r}, not f_p w^2 / (12 v_av) = {want!r} of its own numbers"
    return None


def _short_repr(v) -> str:
    text = repr(v)
    return text if len(text) <= 40 else text[:37] + "..."


def results(out, spec=None, dropped=None) -> list:
    """``[(scene_kwargs, Result or None)]`` of every run of the sweep in ``out``, in spec order.  A finished
    run whose numbers are not physical (:func:`physical_problem`), whose ``result.json`` cannot be read or is
    of another scene, or whose folder is a symbolic link counts as not finished (None); with a list
    ``dropped``, ``"runs/<key>: <why>"`` is appended to it for each.  A ``runs`` that is a link is refused
    (:func:`check_runs_folder`)."""
    spec = spec or read_sweep(out)
    check_runs_folder(out)               # runs read from a linked folder are not the sweep's
    items = []
    for kw in sweep_scenes(spec):
        key = run_key(kw["method"], kw["concentration"], kw["n_particles"], kw["body_force"], kw["seed"])
        res, why = _load_done(Path(out) / RUNS_DIR / key, _scene_dict(kw))
        why = physical_problem(res) if res is not None else why
        if why is not None:
            if dropped is not None:
                dropped.append(f"{RUNS_DIR}/{key}: {why}")
            res = None
        items.append((kw, res))
    return items


def dropped_notes(dropped) -> list:
    """Notes for the runs :func:`results` left out: ``left out runs/<key>: <why>``."""
    return [f"left out {d}; the other runs are used" for d in dropped]


def summarize(out, say=None, include_unfinished=False) -> list:
    """Read every run of the sweep in ``out`` back, write ``summary.csv`` atomically, return its rows
    (:func:`refsim.summary.summary_rows`: runs that reached max_time left out and counted unless
    ``include_unfinished``); ``say(text)`` hears of runs left out as not physical."""
    spec = read_sweep(out)
    dropped: list = []
    rows = summary_rows(results(out, spec, dropped), with_body_force=len(spec["body_forces"]) > 1,
                        include_unfinished=include_unfinished)
    write_csv(Path(out) / SUMMARY_FILE, rows)
    for n in dropped_notes(dropped):
        if say is not None:
            say(f"note: {n}")
    return rows


def fit_sweep(out, include_unfinished=False) -> dict:
    """The fits of ``refsim fit`` for the sweep in ``out`` (:func:`refsim.summary.fits`); ``"dropped"``
    lists the finished runs left out as not physical (:func:`results`).  The cubic fit is through the
    summary's means (runs that reached max_time left out unless ``include_unfinished``); the
    seed-by-seed power-law fits weight every run by its own error."""
    spec = read_sweep(out)
    dropped: list = []
    items = results(out, spec, dropped)
    res = fits(spec, summary_rows(items, with_body_force=True, include_unfinished=include_unfinished), items=items)
    res["dropped"] = dropped
    return res
