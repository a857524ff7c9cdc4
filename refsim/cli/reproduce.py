"""``refsim reproduce``: the paper's figures, the resolution study and the power-law carrier (PNG + CSV)."""
from __future__ import annotations

import sys

from ..reproduce import FIGURES, reproduce
from ..sweep import SweepError
from .sweep import count


def add_parser(sub) -> None:
    p = sub.add_parser("reproduce", help="the paper's figures 4-7 and snapshots (2-3), the resolution study, "
                       "the power-law carrier (PNG + CSV)", description=(
        "Run the sweep a figure needs into DIR/sweep (fig7 also DIR/sweep_2N), resuming an interrupted one, "
        "and write DIR/<fig>.png and DIR/<fig>.csv. figs 4-6 share one sweep; sizes: refsim.reproduce.PRESETS."))
    p.add_argument("figure", choices=FIGURES + ("all",))
    g = p.add_mutually_exclusive_group()
    g.add_argument("--quick", dest="preset", action="store_const", const="quick", help="small, fast (default)")
    g.add_argument("--full", dest="preset", action="store_const", const="full", help="the paper's sizes")
    g.add_argument("--resolution", dest="preset", action="store_const", const="resolution",
                   help="fig7 only: mu_rel against R/a = 2..10, one sweep per (method, N) in DIR/<method>_N<N>")
    p.add_argument("--existing", action="store_true",
                   help="with --resolution: draw from the finished runs in DIR, run nothing")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--workers", metavar="P", help="local worker processes (default: number of CPUs)")
    g.add_argument("--scheduler", metavar="ADDRESS", help="address of a Dask scheduler")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--include-unfinished", action="store_true", dest="include_unfinished",
                   help="keep runs that reached their time cap in the means (default: left out and counted)")
    p.set_defaults(func=cmd_reproduce, preset="quick")


def cmd_reproduce(a) -> int:
    workers = count(a.workers, "--workers") if a.workers else None
    from ..storage import writable_folder
    writable_folder(a.out, "--out")     # a file or an unwritable folder: refused before the work
    try:
        reproduce(a.figure, a.preset, a.out, workers=workers, scheduler=a.scheduler, existing=a.existing,
                  include_unfinished=a.include_unfinished)
    except SweepError as exc:
        print(f"refsim: error: {exc}", file=sys.stderr)
        return 3
    return 0
