"""Running a scene, in rooms of one idea each:

- :mod:`~refsim.runner.loop`: the run loop (:class:`Run`, :func:`start_run`, :func:`run_method`,
  :func:`finish`), signals, the result;
- :mod:`~refsim.runner.contract`: what a method's ``build`` must return (:func:`build_checked`);
- :mod:`~refsim.runner.stopping`: the stopping rule (fixed length, or until steady);
- :mod:`~refsim.runner.report`: progress lines, ETA, the printer of every long job (:class:`Progress`);
- :mod:`~refsim.runner.resume`: checkpoints read back, verified and continued.

This face is the runner's public API: import from ``refsim.runner``.
"""
from ..storage import CHECKPOINT, LEGACY_CHECKPOINT
from .contract import INFO_CONTRACT, MethodContractError, MethodContractWarning, build_checked, check_info
from .loop import MAX_SNAPSHOT_VALUES, Run, RunInterrupted, finish, run_method, run_simulation, start_run
from .loop import _Signals  # noqa: F401  (the run loop's signal guard, named in docs and the sweep)
from .report import Progress, format_seconds
from .resume import load_checkpoint, resume, resume_run
from .stopping import MAX_STEPS

__all__ = ["CHECKPOINT", "LEGACY_CHECKPOINT", "INFO_CONTRACT", "MAX_SNAPSHOT_VALUES", "MAX_STEPS",
           "MethodContractError", "MethodContractWarning", "Progress", "Run", "RunInterrupted", "build_checked",
           "check_info", "finish", "format_seconds", "load_checkpoint", "resume", "resume_run", "run_method",
           "run_simulation", "start_run"]
