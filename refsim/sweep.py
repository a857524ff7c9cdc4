"""Sweeps over methods x concentrations x seeds x particle numbers x body forces (figures 6, 7).

A sweep is a *plan* (the lists above plus the run options shared by every run), a folder
and an executor::

    DIR/sweep.json                         the plan (atomic); another plan is refused
    DIR/runs/<method>_c<c>_N<N>_g<g>_s<seed>/result.json, arrays.npz   one Result per run
    DIR/summary.csv                        one row per (method, c, N, g), atomic

A run is *done* when its folder holds a loadable ``result.json`` of the same scene (it is
written last and atomically by :meth:`refsim.Result.save`), so re-running the same sweep
after an interruption, even ``kill -9``, runs only what is missing; a run that had written a
checkpoint continues from it.  Results are read back from the files in plan order, so the
numbers do not depend on the executor or on the order in which runs finished.

Relative viscosity (figure 6): for one run ``mu_rel = mu_eff(c, seed) / <mu_eff(0)>``, the
reference being the mean over seeds at c = 0 of the same method, N and body force (c = 0 is
added to the plan if missing).  ``mu_rel`` and ``mu_rel_std`` are the mean and sample standard
deviation over seeds, the paper's error bars; ``mu_rel_err`` is the standard error of that mean
including the uncertainty of the c = 0 reference (0 at c = 0, where the ratio is 1 by definition).
"""
from __future__ import annotations

import csv
import io
import itertools
import json
import math
import os
import shutil
import sys
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from pathlib import Path

import numpy as np

from .scene import SceneError
from .storage import atomic_write_bytes, atomic_write_json, read_json

PLAN_FILE, SUMMARY_FILE, RUNS_DIR = "sweep.json", "summary.csv", "runs"
#: Scene fields a sweep passes through unchanged to every run.
RUN_FIELDS = ("steps", "time", "until_steady", "rtol", "max_time", "init", "dt_factor", "viscosity_model",
              "start_mu_rel", "carrier", "behavior_index", "consistency", "n_layers")
COLUMNS = ("method", "concentration", "n_particles", "body_force", "runs", "mu_rel", "mu_rel_std",
           "mu_rel_err", "mu_eff", "mu_eff_std", "v_av", "v_av_std", "parabola_deviation",
           "c_placed", "channel_width", "f_p")


class SweepError(RuntimeError):
    """Some runs of a sweep failed; the others are saved and the summary holds what finished."""


class RunFailed(RuntimeError):
    """One run of a sweep failed (a picklable stand-in for any exception raised in a worker)."""


# --------------------------------------------------------------------------- the plan
def _as_list(name, values, conv, what):
    if values is None or isinstance(values, (str, int, float)):
        values = [values]
    try:
        out = [conv(v) for v in values]
    except (TypeError, ValueError):
        raise SceneError(name, values, what) from None
    if not out:
        raise SceneError(name, values, what)
    return out


def _int(v):
    f = float(v)
    if not f.is_integer():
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


def run_key(method, c, n, g, seed) -> str:
    """Folder name of one run: ``<method>_c<c>_N<N>_g<g>_s<seed>`` (``gdef``: the method's default)."""
    return f"{method}_c{c:g}_N{n}_g{'def' if g is None else format(g, 'g')}_s{seed}"


def make_plan(methods, concentrations, seeds, *, particles=(2500,), body_forces=(None,), seed_start=0,
              notes=None, **fields) -> dict:
    """Validate a sweep and return its plan (a JSON-able dict).  Raises :class:`SceneError`.

    ``seeds`` is a count K (seeds ``seed_start .. seed_start + K - 1``) or a list of seeds;
    ``fields`` are Scene fields shared by every run (``rtol=``, ``max_time=``, ...).
    c = 0 is added when missing (the reference of mu_rel); ``notes`` (a list) is told so.
    """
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
    if 0.0 not in conc:
        conc.append(0.0)
        if notes is not None:
            notes.append("added c = 0, the reference of the relative viscosity")
    unknown = set(fields) - set(RUN_FIELDS)
    if unknown:
        raise SceneError(sorted(unknown)[0], fields[sorted(unknown)[0]],
                         f"a field a sweep passes to every run: {', '.join(RUN_FIELDS)}")
    fields = {k: v for k, v in sorted(fields.items()) if v is not None and v is not False}
    plan = {"methods": methods, "concentrations": sorted(conc), "seeds": seeds, "particles": particles,
            "body_forces": body_forces, "fields": fields}
    keys = set()
    for scene in plan_scenes(plan, validate=True):
        key = run_key(scene["method"], scene["concentration"], scene["n_particles"], scene["body_force"],
                      scene["seed"])
        if key in keys:
            raise SceneError("concentrations", conc, "values that differ in their 6 significant digits")
        keys.add(key)
    return json.loads(json.dumps(plan))


def plan_scenes(plan, validate=False):
    """Scene dicts of every run, in plan order (method, N, body force, c, seed)."""
    import refsim
    for m, n, g, c, s in itertools.product(plan["methods"], plan["particles"], plan["body_forces"],
                                           plan["concentrations"], plan["seeds"]):
        kw = dict(method=m, concentration=c, n_particles=n, seed=s, body_force=g, **plan["fields"])
        yield refsim.make_scene(**kw).to_dict() if validate else kw


def _scene_dict(kw) -> dict:
    import refsim
    return json.loads(json.dumps(refsim.make_scene(**kw).to_dict()))


def _plan_difference(old, new) -> str:
    diff = [f"{k} {old.get(k)!r} there, {new.get(k)!r} asked" for k in new if old.get(k) != new.get(k)]
    return "; ".join(diff) or "a different plan"


def plan_grows(old: dict, new: dict) -> bool:
    """True if ``new`` holds every run of ``old`` with the same run fields (more seeds, concentrations,
    particle numbers, body forces or methods): the sweep then grows in place, its runs kept."""
    if old.get("fields") != new.get("fields"):
        return False
    return all({json.dumps(v) for v in old.get(k, [])} <= {json.dumps(v) for v in new.get(k, [])}
               for k in ("methods", "concentrations", "seeds", "particles", "body_forces"))


def check_folder(out, plan, overwrite=False) -> None:
    """Refuse a folder that holds another plan (unless ``overwrite``) or non-sweep files; a plan that
    only adds runs to the one there (:func:`plan_grows`) is accepted."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise SceneError("out", str(out), "a folder (a file of that name exists)")
    if not out.exists() or overwrite:
        return
    pf = out / PLAN_FILE
    if not pf.exists():
        if any(out.iterdir()):
            raise SceneError("out", str(out), "a new or empty folder, or a sweep folder (holding sweep.json)")
        return
    try:
        old = read_json(pf)["plan"]
    except (OSError, ValueError, KeyError):
        raise SceneError("out", str(out), f"a sweep folder with a readable {PLAN_FILE} (or --overwrite)") from None
    if old != plan and not plan_grows(old, plan):
        raise SceneError("out", str(out), "a folder of the same sweep plan, or of one it extends ("
                         + _plan_difference(old, plan) + "); use --overwrite to replace it, or choose another --out")


# --------------------------------------------------------------------------- one run
def saved_scene(scene: dict) -> dict:
    """A scene dict as saved by any refsim version, completed with today's defaults for the fields
    added since (a new field's default keeps the old behaviour), so that a committed study stays
    done when :class:`refsim.Scene` grows."""
    from dataclasses import asdict
    from .scene import Scene
    return json.loads(json.dumps({**asdict(Scene()), **scene}))


def load_done(folder, scene: dict):
    """The saved :class:`refsim.Result` in ``folder`` if it is whole and of ``scene``, else None."""
    from .result import Result
    try:
        res = Result.load(folder)
    except Exception:  # missing, truncated, unreadable: not done
        return None
    return res if saved_scene(res.scene) == saved_scene(scene) else None


def run_one(kw: dict, folder: str):
    """Run one scene into ``folder`` (continuing its checkpoint if it holds one of this scene).

    Executed in a worker (process, thread or Dask worker); returns the :class:`refsim.Result`
    so the sweep can also save it where workers do not share the sweep's file system.
    """
    try:
        return _run_one(kw, Path(folder))
    except Exception as exc:  # e.g. DivergenceError, whose pickle a process pool cannot send back
        raise RunFailed(f"{type(exc).__name__}: {exc}") from None


def _run_one(kw, folder):
    import refsim
    from .runner import CHECKPOINT
    ck = folder / CHECKPOINT
    if ck.exists():
        try:
            from .checkpoint import read
            same = json.loads(json.dumps(read(ck).scene.to_dict())) == _scene_dict(kw)
        except Exception:  # unreadable checkpoint: start afresh
            same = False
        if same:
            for tmp in folder.glob(".*.tmp"):  # left by a write that was killed
                tmp.unlink()
            return refsim.resume(folder)
    if folder.exists():
        shutil.rmtree(folder)  # a half-written run is never reused
    return refsim.run(out=folder, **kw)


def _die_with_parent():
    """Worker initializer (Linux): a worker dies with the sweep, so ``kill -9`` leaves no orphans."""
    try:
        import ctypes
        import signal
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
        writes a checkpoint at its next chunk boundary, :class:`refsim.runner.RunInterrupted`), and
        wait for them; a Dask cluster's tasks are cancelled."""
        if self.own and self.client is None:
            import signal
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
        Discard a sweep of another plan (its runs too) in ``out``.
    progress : bool or callable
        True: one line per finished run on stderr; a callable gets ``(done, total, key, result_or_exc)``.
    **fields
        Run options shared by every run: ``steps``, ``time``, ``until_steady``, ``rtol``,
        ``max_time``, ``init``, ``dt_factor``, ``viscosity_model``, ``start_mu_rel``, ``carrier``,
        ``behavior_index``, ``consistency``, ``n_layers``.

    Raises
    ------
    SceneError
        bad input or a folder of another plan, before any folder is created or run started.
    SweepError
        some runs failed (the others are saved and summarised).
    """
    notes: list = []
    plan = make_plan(methods, concentrations, seeds, particles=particles, body_forces=body_forces,
                     seed_start=seed_start, notes=notes, **fields)
    out = Path(out)
    check_folder(out, plan, overwrite)
    say = _printer(progress)
    for n in notes:
        say(f"note: {n}")
    tasks = [(run_key(kw["method"], kw["concentration"], kw["n_particles"], kw["body_force"], kw["seed"]), kw)
             for kw in plan_scenes(plan)]
    fresh = overwrite and (out / PLAN_FILE).exists()
    todo = [(k, kw) for k, kw in tasks if fresh or load_done(out / RUNS_DIR / k, _scene_dict(kw)) is None]
    ex = _Executor(workers, scheduler, executor, len(todo)) if todo else None
    try:
        with _lock(out):
            for tmp in [*out.glob(f".{PLAN_FILE}.*.tmp"), *out.glob(f".{SUMMARY_FILE}.*.tmp")]:
                tmp.unlink(missing_ok=True)  # left by a sweep killed while writing
            if fresh:
                shutil.rmtree(out / RUNS_DIR, ignore_errors=True)
                (out / SUMMARY_FILE).unlink(missing_ok=True)
            from . import __version__
            atomic_write_json(out / PLAN_FILE, {"plan": plan, "runs": len(tasks), "refsim_version": __version__})
            say(f"sweep {out}: {len(tasks)} runs, {len(tasks) - len(todo)} already done, {len(todo)} to run")
            failed = _run_all(ex, todo, out, len(tasks), progress, say) if todo else []
            rows = summarize(out)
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


def _run_all(ex, todo, out, total, progress, say) -> list:
    """Submit ``todo`` to the executor, save/report each run as it finishes; return the failures."""
    t0, done, failed = time.monotonic(), total - len(todo), []
    # longest first (largest N, runs with proppant before c = 0), so the workers finish together;
    # results are read back in plan order, so the order of submission changes no number
    todo = sorted(todo, key=lambda t: (-t[1]["n_particles"], t[1]["concentration"] <= 0))
    futures = {ex.ex.submit(run_one, kw, str(out / RUNS_DIR / k)): (k, kw) for k, kw in todo}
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
                say(f"[{done}/{total}] {key}: FAILED {failed[-1][1]}")
            else:
                say(f"[{done}/{total}] {key}: mu_eff = {res.mu_eff:.6g} +- {res.mu_eff_stderr:.2g}, "
                    f"v_av = {res.v_av:.5g}, {res.wall_seconds:.1f} s (sweep {time.monotonic() - t0:.0f} s)")
    return failed


def _lock(out):
    """Hold ``DIR/.lock`` for the sweep's lifetime (released by the OS even on ``kill -9``), so two sweeps
    never run in one folder at once."""
    out.mkdir(parents=True, exist_ok=True)
    fh = open(out / ".lock", "a")
    try:
        import fcntl
        fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except ImportError:  # no fcntl (Windows): no lock
        pass
    except OSError:
        fh.close()
        raise SceneError("out", str(out), "a folder no other sweep is running in (one is running now)") from None
    return fh


def _printer(progress):
    if progress is True:
        return lambda msg: print(msg, file=sys.stderr, flush=True)
    return lambda msg: None


# --------------------------------------------------------------------------- reading back
def read_plan(out) -> dict:
    try:
        return read_json(Path(out) / PLAN_FILE)["plan"]
    except (OSError, ValueError, KeyError):
        raise SceneError("sweep folder", str(out), f"a folder holding a sweep ({PLAN_FILE})") from None


def results(out, plan=None) -> list:
    """``[(scene_kwargs, Result or None)]`` of every run of the sweep in ``out``, in plan order."""
    plan = plan or read_plan(out)
    items = []
    for kw in plan_scenes(plan):
        key = run_key(kw["method"], kw["concentration"], kw["n_particles"], kw["body_force"], kw["seed"])
        items.append((kw, load_done(Path(out) / RUNS_DIR / key, _scene_dict(kw))))
    return items


def _stats(x):
    x = np.asarray(x, float)
    if not x.size:
        return float("nan"), float("nan")
    return float(x.mean()), (float(x.std(ddof=1)) if x.size > 1 else float("nan"))


def summary_rows(items, with_body_force=False) -> list:
    """Summary rows (see the module docstring) from ``[(scene_kwargs, Result or None)]``."""
    from .analysis import mean_std_over_seeds
    groups: dict = {}
    for kw, res in items:
        groups.setdefault((kw["method"], kw["n_particles"], kw["body_force"]), {}) \
              .setdefault(kw["concentration"], []).append(res)
    rows = []
    for (m, n, g), by_c in groups.items():
        ref_runs = [r for r in by_c.get(0.0, []) if r is not None]
        mu0 = np.array([r.mu_eff for r in ref_runs])
        ref, ref_std = _stats(mu0)
        ref_sem = ref_std / math.sqrt(len(mu0)) if len(mu0) else float("nan")
        for c in sorted(by_c):
            runs = [r for r in by_c[c] if r is not None]
            mu = np.array([r.mu_eff for r in runs])
            if len(runs) and np.isfinite(ref):
                st = mean_std_over_seeds(mu / ref)
                rel, rel_std = st.mean, st.std
            else:
                rel = rel_std = float("nan")
            mu_mean, mu_std = _stats(mu)
            sem = mu_std / math.sqrt(len(mu)) if len(mu) else float("nan")
            err = 0.0 if c == 0.0 else rel * math.hypot(sem / mu_mean, ref_sem / ref)
            row = {"method": m, "concentration": c, "n_particles": n, "body_force": g, "runs": len(runs),
                   "mu_rel": rel, "mu_rel_std": rel_std, "mu_rel_err": err, "mu_eff": mu_mean,
                   "mu_eff_std": mu_std}
            row["v_av"], row["v_av_std"] = _stats([r.v_av for r in runs])
            row["parabola_deviation"] = _stats([r.parabola_deviation for r in runs])[0]
            row["c_placed"] = _stats([r.concentration for r in runs])[0]
            row["channel_width"] = _stats([r.channel_width for r in runs])[0]
            row["f_p"] = _stats([r.f_p for r in runs])[0]
            if not with_body_force:
                row.pop("body_force")
            rows.append(row)
    return rows


def summarize(out) -> list:
    """Read every run of the sweep in ``out`` back, write ``summary.csv`` atomically, return its rows."""
    plan = read_plan(out)
    rows = summary_rows(results(out, plan), with_body_force=len(plan["body_forces"]) > 1)
    cols = [c for c in COLUMNS if not rows or c in rows[0]]
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=cols, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: (repr(float(v)) if isinstance(v, float) else ("default" if v is None else v))
                    for k, v in r.items()})
    atomic_write_bytes(Path(out) / SUMMARY_FILE, buf.getvalue().encode())
    return rows


# --------------------------------------------------------------------------- fits
def fit_cubic(rows, k_paper=28.5) -> dict:
    """Least-squares k of mu_s(c)/mu_s(0) = 1 + 2c + k c^3 (the form of eq. (34)) from summary rows
    of one (method, N, body force), at the placed concentrations.

    Generalised least squares with the full covariance of the mu_rel means: the points share the
    c = 0 reference, Cov_ij = r_i r_j s_0^2 + delta_ij r_i^2 s_i^2 with s the relative standard
    errors of the means.  Without seed scatter (one seed, or an exact method) the fit is unweighted
    and k_err comes from the residuals.  Returns k, k_err, chi2_dof, dof, points, weighted.
    """
    ref = [r for r in rows if r["concentration"] == 0.0]
    pts = [r for r in rows if r["concentration"] > 0 and np.isfinite(r["mu_rel"])]
    c = np.array([r["c_placed"] for r in pts])
    y = np.array([r["mu_rel"] for r in pts]) - 1 - 2 * c
    x = c ** 3
    out = {"points": len(pts), "dof": len(pts) - 1, "k_paper": k_paper}
    if not pts:
        return {**out, "k": float("nan"), "k_err": float("nan"), "chi2_dof": float("nan"), "weighted": False}
    sem = lambda r: r["mu_eff_std"] / math.sqrt(r["runs"]) / r["mu_eff"]  # noqa: E731
    s0 = sem(ref[0]) if ref and ref[0]["runs"] else float("nan")
    s = np.array([sem(r) for r in pts])
    r = np.array([p["mu_rel"] for p in pts])
    if np.isfinite(s0) and np.all(np.isfinite(s)) and np.all(s > 0):
        cov = s0 ** 2 * np.outer(r, r) + np.diag((r * s) ** 2)
        W = np.linalg.inv(cov)
        a = float(x @ W @ x)
        k = float(x @ W @ y) / a
        res = y - k * x
        chi2 = float(res @ W @ res)
        return {**out, "k": k, "k_err": 1 / math.sqrt(a), "weighted": True,
                "chi2_dof": chi2 / out["dof"] if out["dof"] > 0 else float("nan")}
    a = float(x @ x)
    k = float(x @ y) / a
    res = y - k * x
    var = float(res @ res) / out["dof"] if out["dof"] > 0 else float("nan")
    return {**out, "k": k, "k_err": math.sqrt(var / a), "chi2_dof": float("nan"), "weighted": False}


def fit_sweep(out) -> dict:
    """The fits of ``refsim fit``: ``{"cubic": [...], "power_law": [...]}`` (see :func:`fit_cubic`; the
    power law (13) per (method, N, c) where body forces were swept, by :func:`refsim.analysis.fit_power_law`)."""
    from .analysis import fit_power_law
    plan = read_plan(out)
    rows = summary_rows(results(out, plan), with_body_force=True)
    cubic, power = [], []
    for m, n, g in itertools.product(plan["methods"], plan["particles"], plan["body_forces"]):
        sel = [r for r in rows if (r["method"], r["n_particles"], r["body_force"]) == (m, n, g)]
        cubic.append({"method": m, "n_particles": n, "body_force": g, **fit_cubic(sel)})
    if len(plan["body_forces"]) > 1:
        for m, n, c in itertools.product(plan["methods"], plan["particles"], plan["concentrations"]):
            sel = [r for r in rows if (r["method"], r["n_particles"], r["concentration"]) == (m, n, c)
                   and r["runs"] and np.isfinite(r["v_av"])]
            entry = {"method": m, "n_particles": n, "concentration": c, "points": len(sel)}
            err = np.array([r["v_av_std"] / math.sqrt(r["runs"]) for r in sel])
            v_err = err if len(sel) and np.all(np.isfinite(err)) and np.all(err > 0) else None
            try:
                f = fit_power_law([r["f_p"] for r in sel], [r["v_av"] for r in sel],
                                  float(np.mean([r["channel_width"] for r in sel])), v_err=v_err)
                entry.update(n=f.n, n_err=f.n_err, M=f.M, M_err=f.M_err, weighted=v_err is not None)
            except ValueError as exc:
                entry.update(error=str(exc))
            power.append(entry)
    return {"cubic": cubic, "power_law": power}


# --------------------------------------------------------------------------- command line
def add_parser(sub) -> None:
    p = sub.add_parser("sweep", help="run methods x concentrations x seeds (x N x body forces)", description=(
        "Run every missing run of a sweep into DIR/runs/<method>_c<c>_N<N>_g<g>_s<seed>/ and write "
        "DIR/summary.csv. Re-running the same command after an interruption runs only what is missing."))
    p.add_argument("--method", required=True, metavar="NAME[,NAME]", help="method name(s), comma-separated, e.g. pd,sph")
    p.add_argument("--concentrations", required=True, metavar="C1,C2,...", help="proppant area fractions, e.g. 0,0.1,0.2,0.3")
    p.add_argument("--seeds", required=True, metavar="K", help="number of seeds K (seeds 0..K-1, or from --seed-start)")
    p.add_argument("--seed-start", default="0", dest="seed_start", metavar="S", help="first seed (default 0)")
    p.add_argument("--particles", default="2500", metavar="N[,N2]", help="particle number(s) N, comma-separated (default 2500)")
    p.add_argument("--body-forces", dest="body_forces", metavar="G1,G2", help="body forces g, comma-separated (default: the "
                   "method's)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--workers", metavar="P", help="local worker processes (default: number of CPUs)")
    g.add_argument("--scheduler", metavar="ADDRESS", help="address of a Dask scheduler, e.g. tcp://host:8786")
    from .cli import add_run_length_arguments
    add_run_length_arguments(p, "each run")
    p.add_argument("--out", required=True, metavar="DIR", help="the sweep folder")
    p.add_argument("--overwrite", action="store_true", help="discard a sweep of another plan in --out")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=cmd_sweep)

    f = sub.add_parser("fit", help="fit 1 + 2c + k c^3 (and n, M of (13)) to a sweep", description=(
        "Weighted least-squares fit of mu_s(c)/mu_s(0) = 1 + 2c + k c^3 per method (eq. 34 has k = 28.5); "
        "where body forces were swept, n and M of eq. (13) per (method, c). --export FILE.json also writes "
        "the fits as a versioned correlation (schema refsim.viscosity-correlation) and FILE.csv beside it; "
        "load it with refsim.theory.load_correlation."))
    f.add_argument("sweep_dir", metavar="SWEEP_DIR")
    f.add_argument("--export", metavar="FILE.json", help="write the fitted correlation (JSON, plus FILE.csv) "
                   "for other codes; the folder must exist")
    f.set_defaults(func=cmd_fit)


def _count(text, name):
    try:
        v = _int(text)
    except (TypeError, ValueError):
        v = None
    if v is None or v < (1 if name != "--seed-start" else 0):
        raise SceneError(name, text, "a positive integer" if name != "--seed-start" else "an integer >= 0")
    if name == "--workers" and v > (os.cpu_count() or 1):
        raise SceneError(name, text, f"at most the {os.cpu_count() or 1} CPUs of this machine (a process each; "
                         "use --scheduler for a cluster)")
    return v


def cmd_sweep(a) -> int:
    kw = dict(methods=parse_list(a.method, str, "--method", "pd,sph"),
              concentrations=parse_list(a.concentrations, float, "--concentrations", "0,0.1,0.2"),
              seeds=_count(a.seeds, "--seeds"), seed_start=_count(a.seed_start, "--seed-start"),
              particles=parse_list(a.particles, _int, "--particles", "900,1800"),
              body_forces=parse_list(a.body_forces, float, "--body-forces", "1e-4,2e-4")
              if a.body_forces else [None],
              workers=_count(a.workers, "--workers") if a.workers else None, scheduler=a.scheduler,
              out=a.out, overwrite=a.overwrite, progress=not a.quiet,
              **{k: getattr(a, k, None) for k in RUN_FIELDS})
    import signal

    def _term(signum, frame):           # SIGTERM like Ctrl-C: stop, checkpoint, summarise
        raise KeyboardInterrupt
    old = signal.signal(signal.SIGTERM, _term)
    try:
        rows = sweep(**kw)
    except SweepError as exc:
        print(f"refsim: error: {exc}", file=sys.stderr)
        return 3
    finally:
        signal.signal(signal.SIGTERM, old)
    print_summary(rows)
    print(f"wrote {Path(a.out) / SUMMARY_FILE}")
    return 0


def print_summary(rows, stream=None) -> None:
    stream = stream or sys.stdout
    print(f"{'method':<9}{'c':>6}{'N':>8}{'runs':>5}{'mu_rel':>10}{'std':>9}{'err':>9}{'mu_eff':>11}"
          f"{'v_av':>11}", file=stream)
    for r in rows:
        g = f"  g = {r['body_force']:g}" if r.get("body_force") is not None else ""
        print(f"{r['method']:<9}{r['concentration']:>6.3g}{r['n_particles']:>8}{r['runs']:>5}{r['mu_rel']:>10.4f}"
              f"{r['mu_rel_std']:>9.4f}{r['mu_rel_err']:>9.4f}{r['mu_eff']:>11.5g}{r['v_av']:>11.5g}{g}", file=stream)


def cmd_fit(a) -> int:
    export = getattr(a, "export", None)
    if export is not None:  # a bad target is refused before any fit
        from .correlation import check_export_path
        check_export_path(export)
    res = fit_sweep(a.sweep_dir)
    print("mu_s(c)/mu_s(0) = 1 + 2c + k c^3 (eq. 34 of the paper: k = 28.5), at the placed concentrations")
    for f in res["cubic"]:
        g = "" if f["body_force"] is None else f", g = {f['body_force']:g}"
        how = ("weighted by the seed scatter, c = 0 reference correlated" if f["weighted"]
               else "unweighted (no seed scatter), error from the residuals")
        print(f"  {f['method']} (N = {f['n_particles']}{g}): k = {f['k']:.4g} +- {f['k_err']:.2g}, "
              f"chi2/dof = {f['chi2_dof']:.3g} ({f['dof']} dof, {f['points']} points; {how})")
    if res["power_law"]:
        print("power law (13): ln v_av = C + (1/n) ln f_p, n and M per (method, c)")
        for f in res["power_law"]:
            head = f"  {f['method']} (N = {f['n_particles']}) c = {f['concentration']:g}:"
            if "error" in f:
                print(f"{head} no fit ({f['error']})")
            else:
                print(f"{head} n = {f['n']:.4g} +- {f['n_err']:.2g}, M = {f['M']:.4g} +- {f['M_err']:.2g} "
                      f"({f['points']} body forces, {'weighted' if f['weighted'] else 'unweighted'})")
    if export is not None:
        from .correlation import export as write_correlation
        notes: list = []
        json_path, csv_path = write_correlation(a.sweep_dir, export, fits=res, notes=notes)
        for n in notes:
            print(f"note: {n}", file=sys.stderr)
        print(f"wrote {json_path} and {csv_path} (load with refsim.theory.load_correlation)")
    return 0
