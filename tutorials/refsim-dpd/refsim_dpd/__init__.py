"""refsim-dpd: an example third-party refsim plugin (Groot-Warren dissipative particle dynamics).

A plugin is just a module with ``@refsim.hookimpl`` functions.  This one is advertised in
``pyproject.toml`` under the entry-point group ``refsim`` (``dpd = "refsim_dpd"``), so an
installed copy is found by ``refsim methods``; in a notebook, ``refsim.registry.register(refsim_dpd)``
does the same for the running session.
"""
from refsim.hookspecs import hookimpl
from refsim.interfaces import ForceModel, Method

from .force import DPDForce, StepClock, dpd_forces_plain, pair_noise, splitmix64
from .method import DPDMethod

__all__ = ["DPDForce", "DPDMethod", "StepClock", "dpd_forces_plain", "pair_noise", "splitmix64"]


@hookimpl
def refsim_register_methods() -> list[type[Method]]:
    """The method: what `refsim run --method dpd` builds."""
    return [DPDMethod]


@hookimpl
def refsim_register_force_models() -> list[type[ForceModel]]:
    """The force model: `tests/test_kit.py` and `refsim.testing` check it through DPDForce.example()."""
    return [DPDForce]
