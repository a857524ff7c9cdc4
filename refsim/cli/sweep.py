"""``refsim sweep``: every missing run of methods x concentrations x seeds (x N x body forces)."""
from __future__ import annotations

import os
import sys
from pathlib import Path

from ..scene import SceneError
from ..summary import print_summary
from ..sweep import RUN_FIELDS, SUMMARY_FILE, SweepError, _int, parse_list, sweep
from .common import add_run_length_arguments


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
    add_run_length_arguments(p, "each run")
    p.add_argument("--out", required=True, metavar="DIR", help="the sweep folder")
    p.add_argument("--overwrite", action="store_true", help="discard a sweep of another plan in --out")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=cmd_sweep)


def count(text, name):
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
              seeds=count(a.seeds, "--seeds"), seed_start=count(a.seed_start, "--seed-start"),
              particles=parse_list(a.particles, _int, "--particles", "900,1800"),
              body_forces=parse_list(a.body_forces, float, "--body-forces", "1e-4,2e-4")
              if a.body_forces else [None],
              workers=count(a.workers, "--workers") if a.workers else None, scheduler=a.scheduler,
              out=a.out, overwrite=a.overwrite, progress=not a.quiet,
              **{k: getattr(a, k, None) for k in RUN_FIELDS})
    import signal

    def _term(signum, frame):           # SIGTERM like Ctrl-C: stop, checkpoint, summarise
        raise KeyboardInterrupt
    # SIGINT explicitly too: a sweep started as a background job of a non-interactive shell (nohup
    # ... &) inherits SIGINT ignored, and would then not stop on Ctrl-C or `kill -INT`
    old = {s: signal.signal(s, _term) for s in (signal.SIGTERM, signal.SIGINT)}
    try:
        rows = sweep(**kw)
    except SweepError as exc:
        print(f"refsim: error: {exc}", file=sys.stderr)
        return 3
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    print_summary(rows)
    print(f"wrote {Path(a.out) / SUMMARY_FILE}")
    return 0
