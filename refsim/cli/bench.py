"""``refsim bench``: throughput per method and N, and the work-precision study."""
from __future__ import annotations

import json
from pathlib import Path


from ..bench import LARGE, SIZES, throughput, work_precision
from .. import registry
from ..runner import Progress
from ..scene import SceneError


def add_parser(sub):
    p = sub.add_parser("bench", help="throughput and work-precision benchmarks",
                       description="Measure particle-steps/s, pairs per particle, steps per neighbour "
                                   "rebuild and peak memory per method and N; optionally speed against error.")
    p.add_argument("--quick", action="store_true", help="small sizes, short timing (under a minute)")
    p.add_argument("--large", action="store_true", help="also N = 1.6e5")
    p.add_argument("--methods", help="comma-separated methods (default: every installed particle method)")
    p.add_argument("--work-precision", action="store_true", dest="work_precision",
                   help="also run the work-precision study (writes PNG and CSV to --out)")
    p.add_argument("--out", default=None, help="folder for work_precision.png/csv")
    p.add_argument("--json", default=None, help="write {'runs': [...]} to this file")
    p.add_argument("--reference", default=None, metavar="DIR",
                   help="instead: time the reference NumPy step in DIR (its bench.py, mkcfg.py) and refsim's step "
                        "at N = 4e4, c = 0.15 alternately, pinned to one core, and print the ratios "
                        "(refsim.against_reference)")
    p.add_argument("--rounds", type=int, default=5, help="with --reference: A B rounds (default 5)")
    p.add_argument("--kernel", default="auto", metavar="K[,K]",
                   help="pair kernels to time (refsim.kernels): numpy, compiled, auto (default: compiled when "
                        "numba imports), or a comma-separated list (e.g. numpy,compiled: each in turn)")
    p.set_defaults(func=cmd_bench)


def cmd_bench(a) -> int:
    ms = registry.particle_methods() if a.methods is None else [m for m in a.methods.split(",") if m]
    for m in ms:
        if m not in registry.particle_methods():
            raise SceneError("methods", m, "particle methods among " + ", ".join(registry.particle_methods()))
    if a.work_precision and not a.out:
        raise SceneError("--out", None, "a folder for the work-precision PNG and CSV")
    from ..storage import writable_file, writable_folder
    if a.json:                          # a bad target is refused before the work, not after
        writable_file(a.json, "--json")
    if a.work_precision:
        writable_folder(a.out, "--out")
    from ..machine import describe, machine_info
    from ..kernels import resolve
    kerns = list(dict.fromkeys(resolve(k) for k in a.kernel.split(",") if k))  # compiled without numba: refused
    if not kerns:
        raise SceneError("--kernel", a.kernel, "numpy, compiled or auto (or a comma-separated list)")
    if a.reference:
        ref = Path(a.reference)
        if not ((ref / "bench.py").is_file() and (ref / "mkcfg.py").is_file()):
            raise SceneError("--reference", a.reference, "a folder holding the reference step's bench.py and mkcfg.py "
                             "")
        if not 1 <= a.rounds <= 100:
            raise SceneError("--rounds", a.rounds, "a number of rounds from 1 to 100")
        from ..against_reference import main as against_reference
        return against_reference([str(ref), "--rounds", str(a.rounds), "--methods", ",".join(ms),
                                  "--kernels", ",".join(kerns)] + (["--json", a.json] if a.json else []))
    print(f"machine: {describe()}")
    sizes = (2500, 10000) if a.quick else SIZES + (LARGE if a.large else ())
    seconds = 2.0 if a.quick else 6.0
    concs = (0.15,) if a.quick else (0.0, 0.15)
    print("compile s: the compiled kernel's first call in a fresh process (numba compiling, or loading its "
          "on-disk cache), apart from the steps")
    print(f"{'method':<7}{'kernel':>9}{'N':>8}{'c':>6}{'Mps/s':>8}{'pairs/p':>9}{'steps/rebuild':>15}{'RSS MB':>9}"
          f"{'compile s':>11}")

    def show(r):
        print(f"{r['method']:<7}{r['kernel']:>9}{r['n_particles']:>8}{r['concentration']:>6.2f}"
              f"{r['particle_steps_per_second'] / 1e6:>8.3f}{r['pairs_per_particle']:>9.1f}"
              f"{r['steps_per_rebuild']:>15.1f}{r['peak_rss_mb']:>9.0f}{r['compile_seconds']:>11.2f}", flush=True)
    rows = throughput(ms, sizes, concs, seconds, progress=show, kernels=kerns)
    if a.json:
        from ..storage import atomic_write_json
        keys = ("method", "kernel", "numba_version", "threads", "n_particles", "concentration",
                "particle_steps_per_second", "pairs_per_particle", "steps_per_rebuild", "peak_rss_mb",
                "compile_seconds")
        atomic_write_json(a.json, {"runs": [{k: r[k] for k in keys} for r in rows],
                                   "machine": machine_info()})
    if a.work_precision:
        printer, done = Progress("work-precision", unit="rows"), [0]

        def row_done(r):
            done[0] += 1
            printer.event(done[0], json.dumps(r))
        wp = work_precision(quick=a.quick, out=a.out, progress=row_done)
        print(f"work-precision: {len(wp)} rows -> {Path(a.out) / 'work_precision.png'}")
    return 0
