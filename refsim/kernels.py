"""Which pair kernel a run uses: the NumPy one (the reference) or its compiled twin.

Every force model is written first in NumPy (:mod:`refsim.forces`, :mod:`refsim_sph.force`): that
code is the specification, the one the docs teach and every other kernel is tested against.  A
force model may also carry a compiled twin of its pair loops (plain loops compiled by numba, the
optional ``fast`` extra: ``pip install -e ".[fast]"``); it says so with the class attribute
``compiled_kernel = True`` and picks the loop by its instance attribute ``kernel``
(``"numpy"`` or ``"compiled"``, unset = ``"numpy"``).

The run option ``kernel`` (:attr:`refsim.Scene.kernel`, ``refsim run --kernel``) chooses:

``"numpy"``
    the NumPy kernels everywhere;
``"compiled"``
    the compiled twins where a force model has one (a :class:`refsim.SceneError` before any work
    when numba does not import);
``"auto"`` (default)
    ``"compiled"`` when numba imports, else ``"numpy"``.

The twins sum every pair quantity in pair order, one pair after the other, into one array per
particle quantity (no threads, no atomics): the same order as the NumPy path's ``np.bincount``
and sparse incidence products, and the same floating-point operations per pair in the same order,
so the two kernels agree to the bit on the machines measured (the tests ask 1e-12 relative).

The kernel is a property of the process, not of the run's state: it is chosen when a run is built
(:func:`apply`, called by :func:`refsim.runner.start_run`) and again when a run is resumed (the
attribute is ``checkpoint_transient``), and :func:`record` says in ``result.json`` which one ran.
"""
from __future__ import annotations

from .scene import SceneError, check_kernel

_NUMBA = None          # None: not tried; False: not importable; else the module


def numba_module():
    """The numba module, or None when it does not import (tried once per process)."""
    global _NUMBA
    if _NUMBA is None:
        try:
            import numba
            _NUMBA = numba
        except Exception:  # noqa: BLE001 - ImportError, or a numba broken against this NumPy
            _NUMBA = False
    return _NUMBA or None


def numba_version() -> str | None:
    nb = numba_module()
    return None if nb is None else str(nb.__version__)


def missing_message() -> str:
    return 'the compiled kernel needs numba: pip install -e ".[fast]" (or pip install numba), or use kernel = "numpy"'


def resolve(kernel: str) -> str:
    """``"numpy"`` or ``"compiled"`` for the run option ``kernel`` (see the module docstring);
    raises :class:`refsim.SceneError` for ``"compiled"`` without numba or an unknown name
    (:func:`refsim.scene.check_kernel`)."""
    if check_kernel(kernel) == "numpy":
        return "numpy"
    if numba_module() is None:
        if kernel == "compiled":
            raise SceneError("kernel", kernel, missing_message())
        return "numpy"
    return "compiled"


def apply(sim, kernel: str) -> str:
    """Set the kernel of every force model of ``sim`` that has a compiled twin; return the resolved
    name (``"numpy"`` or ``"compiled"``)."""
    used = resolve(kernel)
    for fm in getattr(sim, "forces", ()):
        if getattr(type(fm), "compiled_kernel", False):
            fm.kernel = used
    nl = getattr(sim, "nlist", None)          # the per-step pair geometry (refsim.pairs.Pairs.update)
    if nl is not None:
        nl.kernel = used
        if nl.pairs is not None:
            nl.pairs.kernel = used
    return used


def uses_compiled(fm) -> bool:
    """Whether force model ``fm`` runs its compiled twin (``kernel`` unset or None: NumPy)."""
    return getattr(fm, "kernel", None) == "compiled"


def record(sim) -> dict:
    """What ``result.json`` says of the kernels: ``kernel`` (``"compiled"`` when any force model ran
    its compiled twin, else ``"numpy"``), ``numba`` (its version, or None) and ``threads`` (threads
    of the pair loops: the compiled twins are serial, 1)."""
    compiled = any(uses_compiled(fm) for fm in getattr(sim, "forces", ()))
    return {"kernel": "compiled" if compiled else "numpy",
            "numba": numba_version() if compiled else None,
            "threads": 1}


def warm_up() -> float:
    """Compile (or load from numba's on-disk cache) the core's compiled twins (:mod:`refsim.compiled`)
    on a tiny input; returns the seconds it took.  :func:`refsim.registry.warm_up` adds each installed
    method's."""
    import time
    t0 = time.perf_counter()
    from . import compiled
    compiled.warm_up()
    return time.perf_counter() - t0
