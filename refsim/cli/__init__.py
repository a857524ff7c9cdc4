"""The ``refsim`` command line: one module per subcommand, each with ``add_parser(sub)`` and its
``cmd_<name>(args)`` (the contract docs and outside checks rely on)."""
from __future__ import annotations

import argparse
import sys

from ..scene import SceneError
from . import animate, bench, fit, methods, oracle, plot, reproduce, run, sweep
from .common import _Parser, _quiet_stdout

#: the subcommands, in the order ``refsim --help`` lists them
SUBCOMMANDS = (methods, run, sweep, fit, reproduce, oracle, bench, plot, animate)


def build_parser() -> argparse.ArgumentParser:
    from ..version import __version__
    p = _Parser(prog="refsim", description=(
        "Particle dynamics and SPH of a proppant suspension in a narrow channel "
        "(reference implementation)."))
    p.add_argument("--version", action="version", version=f"refsim {__version__}")
    sub = p.add_subparsers(dest="command", required=True)
    for module in SUBCOMMANDS:
        module.add_parser(sub)
    return p


def main(argv=None) -> int:
    try:
        return _main(argv)
    except BrokenPipeError:  # the reader of stdout went away (`refsim ... | head`): stop quietly
        _quiet_stdout()
        return 141           # 128 + SIGPIPE, what a shell reports for a command killed by the pipe


def _main(argv=None) -> int:
    parser = build_parser()
    try:
        a = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version, usage errors
        return int(exc.code or 0)
    try:
        return int(a.func(a) or 0)
    except SceneError as exc:
        print(f"refsim: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:
        from ..runner import RunInterrupted
        print(f"refsim: interrupted: {exc}" if isinstance(exc, RunInterrupted) else "refsim: interrupted",
              file=sys.stderr)
        return 130
    except BrokenPipeError:
        raise
    except Exception as exc:  # DivergenceError and friends: one clear line, no traceback
        from ..runner import MethodContractError
        from ..simulation import DivergenceError
        if isinstance(exc, DivergenceError):
            print(f"refsim: error: {exc}", file=sys.stderr)
            return 3
        if isinstance(exc, MethodContractError):
            print(f"refsim: error: {exc}", file=sys.stderr)
            return 1
        raise

