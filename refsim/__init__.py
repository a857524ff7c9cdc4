"""refsim: a pure-NumPy reference implementation of particle dynamics (PD) and SPH for a
proppant suspension flowing in a narrow channel, with the analytic Poiseuille/Einstein models.

Quick use::

    import refsim
    res = refsim.run(method="sph", concentration=0.15, n_particles=2500, seed=1)
    print(res.v_av, res.v_av_stderr, res.mu_eff)
"""
from __future__ import annotations

__version__ = "0.1.0"

from .hookspecs import hookimpl  # noqa: E402
from .interfaces import ForceModel, Integrator, Method, Thermostat  # noqa: E402
from .result import Result  # noqa: E402
from .scene import Scene, SceneError, load_scene, validate  # noqa: E402
from .simulation import DivergenceError, LeapFrog, Simulation  # noqa: E402

__all__ = ["run", "resume", "make_scene", "Scene", "SceneError", "Result", "Simulation", "LeapFrog",
           "ForceModel", "Integrator", "Thermostat", "Method", "DivergenceError", "hookimpl",
           "load_scene", "methods", "__version__"]


def methods() -> dict:
    """Installed methods: ``{name: plugin_name}``."""
    from .plugins import methods as _m
    return {k: v[1] for k, v in _m().items()}


def make_scene(scene=None, **fields) -> Scene:
    """A validated :class:`Scene` from a Scene, a TOML path, or keyword fields.

    ``particles=`` is accepted as an alias of ``n_particles``.
    """
    from .plugins import get_method, methods as _methods
    from .scene import scene_from_mapping
    if "particles" in fields:
        fields["n_particles"] = fields.pop("particles")
    given = {k: v for k, v in fields.items() if v is not None}
    scene_from_mapping(given)  # rejects unknown keywords
    if scene is None:
        sc = Scene(**given)
    else:
        sc = (scene if isinstance(scene, Scene) else load_scene(scene)).replace(**given)
    sc = validate(sc, methods=list(_methods()))
    method = get_method(sc.method)
    if sc.carrier not in method.carriers:
        raise SceneError("carrier", sc.carrier,
                         f"{' or '.join(method.carriers)} (the carriers method {sc.method} can simulate)")
    method.validate(sc)
    return sc


def run(scene=None, *, out=None, progress=None, checkpoint_every=None, overwrite=False, plan=False,
        **fields) -> Result:
    """Run a channel scene and return its :class:`Result` (also saved to ``out`` if given).

    Parameters
    ----------
    scene : Scene, path to a TOML file, or None
        Fields may also be given as keywords (``method="pd", concentration=0.15, ...``).
    out : path, optional
        Folder for ``result.json``, ``arrays.npz`` and checkpoints.
    progress : callable, optional
        ``progress(run)`` called about once a second.
    checkpoint_every : int, optional
        Checkpoint every K steps (default: every 60 s when ``out`` is given).
    overwrite : bool
        Allow ``out`` to hold a result of a different scene.
    plan : bool
        Plan the run from ``rtol`` (:func:`refsim.plan.plan_run`): choose N (unless given), the
        time step and the averaging window (``max_time``) so that mu_eff reaches the relative
        standard error ``rtol`` at the least predicted cost; an rtol out of reach raises
        :class:`SceneError` before any work.  Ignored for runs of fixed ``steps`` or ``time``.
    """
    from .plugins import get_method
    checkpoint_every = _checkpoint_every(checkpoint_every)
    if plan:
        from .plan import plan_fields
        _, fields = plan_fields(scene, **fields)
    sc = make_scene(scene, **fields)
    if out is not None:
        from .storage import check_out_folder
        check_out_folder(out, sc, overwrite)
    return get_method(sc.method).run(sc, progress=progress, out=out, checkpoint_every=checkpoint_every)


def resume(out, *, progress=None, checkpoint_every=None) -> Result:
    """Continue a stopped run from its folder; the result equals an uninterrupted run's."""
    from .runner import resume as _resume
    return _resume(out, progress=progress, checkpoint_every=_checkpoint_every(checkpoint_every))


def _checkpoint_every(k):
    """None, or a whole number of steps >= 1 (0 would silently switch checkpoints off)."""
    import numbers
    if k is None:
        return None
    if isinstance(k, bool) or not isinstance(k, numbers.Integral) or k < 1:
        raise SceneError("checkpoint_every", k, "a whole number of steps >= 1 (omit it for a checkpoint every 60 s)")
    return int(k)
