"""What every ``refsim`` subcommand shares: one-line usage errors, progress lines, result lines that
survive a closed pipe, and the run-length options of ``run`` and ``sweep``."""
from __future__ import annotations

import argparse
import os
import sys

from ..runner import Progress
from ..scene import SceneError


class UsageError(SceneError):
    pass


class _Parser(argparse.ArgumentParser):
    """argparse that reports a usage error as one line (exit code 2), like every other bad input."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _progress_printer(stream=None, every: float = 10.0, tty=None):
    """Progress of a run (:meth:`refsim.runner.Run.progress_text`: what the stopping rule waits for and
    an ETA) through :class:`refsim.runner.Progress`: one updating line on a terminal, a line every
    ``every`` s otherwise, and the last line when the run ends; the run's notes once, at its start."""
    out = Progress("run", stream=stream, every=every, tty=tty)
    noted = [False]

    def show(run):
        if not noted[0]:
            noted[0] = True
            for line in getattr(run, "notes", ()):
                out.note(line)
        out.line(run.progress_text(), final=run.done)

    def building(scene):
        """Called by the runner once the scene is validated, before the build (the set-up and any
        equilibration print nothing themselves and take minutes at large N)."""
        out.note(f"building the scene ({scene.method}, N = {scene.n_particles}, c = {scene.concentration:g}, "
                 f"seed {scene.seed}): set-up and equilibration, minutes at large N; progress lines follow")
    show.building = building
    show.printer = out
    return show


def _quiet_stdout() -> None:
    """Point stdout at /dev/null after its reader went away (``refsim ... | head``), so that later
    writes and the flush at exit do not raise BrokenPipeError again."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError, AttributeError):
        pass


def _say(text: str = "") -> None:
    """Print a line of results; a closed stdout (``| head``) drops it and the work goes on."""
    try:
        print(text, flush=True)
    except BrokenPipeError:
        _quiet_stdout()


def add_run_length_arguments(p, what: str = "the run") -> None:
    """The run-length and start options shared by ``refsim run`` and ``refsim sweep``."""
    from ..scene import INITS
    g = p.add_mutually_exclusive_group()
    g.add_argument("--steps", type=int, help=f"number of time steps of {what}")
    g.add_argument("--time", type=float, help=f"simulated time of {what}")
    g.add_argument("--until-steady", action="store_true", default=None, dest="until_steady",
                   help=f"stop {what} at steady state with relative standard error --rtol (the default)")
    p.add_argument("--rtol", type=float, help="asked relative standard error of v_av (default 0.03); "
                   "`refsim run --rtol R` also plans N, dt and the window from it")
    p.add_argument("--max-time", type=float, dest="max_time", help=f"cap on simulated time of {what}")
    p.add_argument("--init", choices=list(INITS), help="start profile")
    p.add_argument("--start-mu-rel", type=float, dest="start_mu_rel", metavar="MU_REL",
                   help="with --init suspension: start from the Poiseuille profile of this mu_s/mu_f "
                        "(e.g. measured at a coarser N) instead of fit (34)")
    from ..scene import TRANSIENTS
    p.add_argument("--transient", choices=list(TRANSIENTS),
                   help="end of the start-up transient of an until-steady run: the method's bound set before "
                        "the run (assumed, the default) or the decay fitted to the run's own series (measured)")
    p.add_argument("--dt-factor", type=float, dest="dt_factor", help="time step as a fraction of t*")
    from ..scene import CARRIERS
    p.add_argument("--carrier", choices=list(CARRIERS), help="carrier rheology (8) (default newtonian)")
    p.add_argument("--behavior-index", type=float, dest="behavior_index", metavar="N",
                   help="behaviour index n of a power-law carrier (8)")
    p.add_argument("--consistency", type=float, metavar="M",
                   help="consistency M of a power-law carrier (8) (default: the wall viscosity of the Newtonian one)")
    from ..scene import KERNELS
    p.add_argument("--kernel", choices=list(KERNELS),
                   help="pair loops: numpy (the reference), compiled (numba, the fast extra: same numbers to "
                        "round-off) or auto (default: compiled when numba imports)")


