"""The contract between a method and the run loop: what ``Method.build`` must return.

A method's :class:`~refsim.simulation.Simulation` carries a :class:`refsim.interfaces.RunInfo`; every
field the runner reads is declared there with its type, whether it is required and what it is for.
:func:`build_checked` builds and checks, reporting a field out of contract as a
:class:`MethodContractError` naming the method, the field and its purpose, before the first step."""
from __future__ import annotations

import re
import warnings
from dataclasses import fields
from typing import TYPE_CHECKING, Any

import numpy as np

from ..interfaces import InfoError, Method, RunInfo, _number

if TYPE_CHECKING:
    from ..scene import Scene
    from ..simulation import Simulation


# ------------------------------------------------------------------------- the method -> runner contract
class MethodContractError(RuntimeError):
    """A method's ``build`` returned a :class:`~refsim.simulation.Simulation` that breaks the contract
    the runner relies on (:class:`refsim.interfaces.RunInfo`): a bug in the method, not in the scene.

    ``method`` names the method, ``key`` the :class:`RunInfo` field (or ``"speed_limit"``) at fault."""

    def __init__(self, method: str, key: str, problem: str, purpose: str):
        self.method, self.key = method, key
        super().__init__(f"method {method!r} broke the runner's contract: {problem}; the runner needs it "
                         f"for {purpose} (docs/plugins.md, section 3)")

    def __reduce__(self):  # picklable across process pools
        return (_contract_error, (self.method, self.key, str(self)))


def _contract_error(method, key, message):
    exc = MethodContractError.__new__(MethodContractError)
    exc.method, exc.key = method, key
    RuntimeError.__init__(exc, message)
    return exc


class MethodContractWarning(UserWarning):
    """A :class:`RunInfo` field the runner can do without, at a cost the warning names."""


#: The contract, by field of :class:`RunInfo`: ``key: (when required, what for, check)``.
INFO_CONTRACT = {f.name: (f.metadata["required"], f.metadata["purpose"], f.metadata["check"])
                 for f in fields(RunInfo)}


def build_checked(method: Method, scene: Scene, rng: np.random.Generator) -> Simulation:
    """``method.build(scene, rng)``, with a :class:`RunInfo` value out of its contract reported as
    :class:`MethodContractError` naming the method, then :func:`check_info`."""
    try:
        sim = method.build(scene, rng)
    except InfoError as exc:
        raise MethodContractError(getattr(method, "name", "?"), exc.key, f"RunInfo.{exc.key} = {exc.problem}", exc.purpose) from None
    except TypeError as exc:
        missing = re.search(r"RunInfo\.__init__\(\) missing .*?'(\w+)'", str(exc))
        if missing is None:
            raise
        key = missing.group(1)
        raise MethodContractError(getattr(method, "name", "?"), key, f"RunInfo lacks {key!r}", INFO_CONTRACT[key][1]) from None
    check_info(sim, getattr(method, "name", type(method).__name__))
    return sim


def check_info(sim: Any, method_name: str = "?") -> None:
    """Check what only the simulation can tell of its :class:`RunInfo` (the values were checked when
    it was made): that ``sim.info`` is one, ``overlap_tolerance`` where there are rigid bodies, a
    finite ``speed_limit``; warn (:class:`MethodContractWarning`) for a left-out ``relaxation_time``.
    Raises :class:`MethodContractError` naming the field and what it is for."""
    info = getattr(sim, "info", None)
    if not isinstance(info, RunInfo):
        raise MethodContractError(method_name, "info", f"sim.info is a {type(info).__name__}, not a "
                                  "refsim.RunInfo", "everything it reports")
    bodies = getattr(sim, "bodies", None)
    if bodies is not None and getattr(bodies, "n", 0) > 0 and info.overlap_tolerance is None:
        raise MethodContractError(method_name, "overlap_tolerance", "RunInfo lacks 'overlap_tolerance' (the "
                                  "simulation has rigid bodies)", INFO_CONTRACT["overlap_tolerance"][1])
    if not info.relaxation_time_given:
        warnings.warn(f"method {method_name!r}: RunInfo has no 'relaxation_time' "
                      f"({INFO_CONTRACT['relaxation_time'][1]}), so its error bars are blocking-only, 3-4x "
                      f"too small for a fluctuating particle fluid; set it, or set it to None for a method "
                      f"without a fluctuating slow mode (docs/plugins.md, section 3)", MethodContractWarning,
                      stacklevel=2)
    # RunInfo carries the speed limit and the stability interval (a sim.info assigned after the
    # Simulation was made is taken here); the simulation's own attribute, what a method set before
    # refsim 0.2, stands in for a RunInfo that leaves the speed limit out
    if info.speed_limit is not None or info.stability_every:
        sim.set_info(info)
    limit = getattr(sim, "speed_limit", None)
    if _number(0.0, lo_open=True)(limit):
        raise MethodContractError(method_name, "speed_limit", f"RunInfo.speed_limit (or sim.speed_limit) = "
                                  f"{limit!r} is not a finite number > 0", INFO_CONTRACT["speed_limit"][1])

