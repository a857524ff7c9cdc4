"""refsim's step against the reference NumPy step, alternated in one run (A B A B), one core:
``refsim bench --reference DIR``, or

    python -m refsim.against_reference REFERENCE_DIR [--rounds 5] [--particles 40000]
                                       [--concentration 0.15] [--methods sph,pd] [--chunk 32768,16384]
                                       [--kernels numpy,compiled]

REFERENCE_DIR is a folder holding the reference's ``bench.py`` and ``mkcfg.py``.  It

1. builds the reference's configurations with its ``mkcfg.py`` in a temporary folder;
2. builds refsim's channel scene (walls, proppant at ``--concentration``) once per method and
   keeps it as a pickle (the SPH equilibration is cached by refsim anyway), so a round times only
   the step;
3. runs, for ``--rounds`` rounds, per method: the reference ``bench.py METHOD verlet N resort=1
   chunk=32768 steps=S reps=R`` and then refsim's step at each ``--chunk`` block size
   (:data:`refsim.forces.CHUNK`) and each ``--kernels`` pair kernel (:mod:`refsim.kernels`; the
   compiled one when numba imports), every one in a fresh process pinned to core 0 with
   ``taskset`` where available;
4. prints the median and range over rounds of particle-steps/s of each, the ratio of the medians
   and the median of the per-round ratios, with the CPU model and caches.

Both codes are timed the same way: 3 warm-up steps, then ``R`` repetitions of ``S`` steps, the
median wall time of a repetition (``time.perf_counter``); refsim's particle count is that of its
state (fluid, wall rows and members).  The compiled kernel's first call (compiling, or loading
numba's on-disk cache) is timed apart (``compile_s``) and falls in the warm-up, not in the steps.  Timings on a shared machine are noisy: only the ratios of
one run mean something.
"""
from __future__ import annotations

import argparse
import json
import os
import pickle
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ENV1 = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def pinned(cmd: list[str]) -> list[str]:
    return (["taskset", "-c", "0"] + cmd) if shutil.which("taskset") else cmd


def child(method: str, pickle_path: str, steps: int, reps: int, chunk: int, kernel: str = "numpy") -> None:
    """Time refsim's whole step (pairs, forces, integration, thermostat; observers off)."""
    import numpy as np
    import refsim.forces
    from refsim import kernels, registry
    refsim.forces.CHUNK = chunk
    t0 = time.perf_counter()
    if kernels.resolve(kernel) == "compiled":
        registry.warm_up()
    compile_s = time.perf_counter() - t0
    with open(pickle_path, "rb") as fh:
        sim = pickle.load(fh)
    used = kernels.apply(sim, kernel)
    sim.nlist.pairs, sim.needs_forces = None, True
    sim.run(3)
    ts = []
    for _ in range(reps):
        t0 = time.perf_counter()
        sim.run(steps)
        ts.append((time.perf_counter() - t0) / steps)
    import resource
    t = float(np.median(ts))
    print(json.dumps({"psps": sim.state.n / t, "t_step_ms": 1e3 * t, "n": int(sim.state.n), "kernel": used,
                      "numba": kernels.numba_version() if used == "compiled" else None, "compile_s": compile_s,
                      "maxrss_MB": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))


def build(method: str, n: int, c: float, path: Path) -> int:
    import numpy as np
    from refsim.registry import get_method, make_scene
    sc = make_scene(method=method, n_particles=n, concentration=c, seed=0, steps=1)
    sim = get_method(sc.method).build(sc, np.random.default_rng(0))
    sim.watch_every = 10                 # the divergence watch stays on, as in `refsim bench`
    sim.run(5)
    with open(path, "wb") as fh:
        pickle.dump(sim, fh)
    return int(sim.state.n)


def run_json(cmd, env) -> dict:
    out = subprocess.run(pinned(cmd), env=env, capture_output=True, text=True, check=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def stats(xs):
    return statistics.median(xs), min(xs), max(xs)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("reference", nargs="?", default=None,
                    help="the folder of the reference step (its bench.py and mkcfg.py)")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--particles", type=int, default=40000)
    ap.add_argument("--concentration", type=float, default=0.15)
    ap.add_argument("--methods", default="sph,pd")
    ap.add_argument("--chunk", default="32768", help="comma-separated refsim block sizes to compare")
    ap.add_argument("--kernels", default="numpy", help="comma-separated refsim pair kernels to compare "
                    "(numpy, compiled; refsim.kernels)")
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--json", default=None, help="also write all measurements to this file")
    ap.add_argument("--child", nargs=6, help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.child:
        m, p, s, r, ch, k = a.child
        child(m, p, int(s), int(r), int(ch), k)
        return 0
    if a.reference is None:
        ap.error("give the folder of the reference step (its bench.py and mkcfg.py)")
    from refsim.machine import describe, machine_info
    ref = Path(a.reference).resolve()
    methods = [m for m in a.methods.split(",") if m]
    chunks = [int(x) for x in a.chunk.split(",") if x]
    from refsim import kernels as _k
    kerns = [_k.resolve(x) for x in a.kernels.split(",") if x]       # compiled without numba: refused here
    codes = [(ch, k) for k in dict.fromkeys(kerns) for ch in chunks]
    tmp = Path(tempfile.mkdtemp(prefix="refsim-vsref-"))
    env = dict(os.environ, **ENV1, PROTO_CFG=str(tmp))
    try:
        print(f"machine: {describe()}", flush=True)
        print(f"reference: {ref}; configurations in {tmp}", flush=True)
        subprocess.run([sys.executable, str(ref / "mkcfg.py")], env=env, check=True, capture_output=True)
        n_ref = {2500: 2500, 10000: 10000, 40000: 40000, 160000: 160000}.get(a.particles)
        if n_ref is None:
            raise SystemExit("--particles must be one of the reference's sizes 2500, 10000, 40000, 160000")
        pk = {}
        for m in methods:
            pk[m] = tmp / f"refsim_{m}.pkl"
            n = build(m, a.particles, a.concentration, pk[m])
            print(f"refsim {m}: {n} particles (N = {a.particles}, c = {a.concentration}) built", flush=True)
        rows = {}
        for k in range(a.rounds):
            for m in methods:
                r = run_json([sys.executable, str(ref / "bench.py"), m, "verlet", str(n_ref), "resort=1",
                              "chunk=32768", f"steps={a.steps}", f"reps={a.reps}"], env)
                rows.setdefault(("reference", m, 0, ""), []).append(r)
                for ch, kern in codes:
                    r = run_json([sys.executable, "-m", "refsim.against_reference", "--child", m, str(pk[m]),
                                  str(a.steps), str(a.reps), str(ch), kern], env)
                    rows.setdefault(("refsim", m, ch, kern), []).append(r)
            print(f"round {k + 1}/{a.rounds}: " + ", ".join(
                f"{code} {m}{'' if not ch else f' {kern} [{ch}]'} {v[-1]['psps'] / 1e6:.2f}M"
                for (code, m, ch, kern), v in rows.items()), flush=True)
        print(f"\nparticle-steps/s, median [range] over {a.rounds} rounds (A B A B, "
              f"{'pinned to core 0' if shutil.which('taskset') else 'not pinned'}), N = {a.particles}, "
              f"c = {a.concentration} (refsim), periodic fluid (reference)")
        print(f"{'code':<36}{'median':>10}{'range':>22}{'ratio of medians':>19}{'median ratio':>14}{'RSS MB':>8}"
              f"{'compile s':>11}")
        for m in methods:
            ref_ps = [r["psps"] for r in rows[("reference", m, 0, "")]]
            rm = statistics.median(ref_ps)
            print(f"{'reference ' + m:<36}{rm / 1e6:>9.3f}M{f'[{min(ref_ps) / 1e6:.3f}-{max(ref_ps) / 1e6:.3f}]':>22}"
                  f"{'1':>19}{'1':>14}{statistics.median(r['maxrss_MB'] for r in rows[('reference', m, 0, '')]):>8.0f}")
            for ch, kern in codes:
                got = rows[("refsim", m, ch, kern)]
                v = [r["psps"] for r in got]
                med, lo, hi = stats(v)
                per = statistics.median(x / y for x, y in zip(v, ref_ps))
                print(f"{f'refsim {m} {kern} (block {ch})':<36}{med / 1e6:>9.3f}M"
                      f"{f'[{lo / 1e6:.3f}-{hi / 1e6:.3f}]':>22}{med / rm:>19.2f}{per:>14.2f}"
                      f"{statistics.median(r['maxrss_MB'] for r in got):>8.0f}"
                      f"{statistics.median(r.get('compile_s', 0.0) for r in got):>11.2f}")
        if a.json:
            Path(a.json).write_text(json.dumps({"machine": machine_info(), "args": vars(a),
                                                "runs": {"|".join(map(str, k)): v for k, v in rows.items()}},
                                               indent=1))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
