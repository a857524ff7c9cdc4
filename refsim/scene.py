"""Channel scenes (section 4): what to simulate, validated before any work.

A :class:`Scene` comes from keyword arguments or a TOML file.  Every field is
checked by :func:`validate`; a bad field raises :class:`SceneError` naming the
field, the value and what is allowed.
"""
from __future__ import annotations

import math
import numbers
import tomllib
from dataclasses import asdict, dataclass, fields, replace

from numpy import bool_ as np_bool


class SceneError(ValueError):
    """A scene field is invalid.  ``field``, ``value`` and ``allowed`` say which and why."""

    def __init__(self, field: str, value, allowed: str):
        self.field, self.value, self.allowed = field, value, allowed
        super().__init__(f"{field} = {value!r} is not allowed: {allowed}")


INITS = ("poiseuille", "rest", "suspension")
#: the carrier fluid's rheology (8): Newtonian, or power law mu = M gamma_dot^(n - 1)
CARRIERS = ("newtonian", "power-law")
#: how an until-steady run bounds its start-up transient (:attr:`Scene.transient`)
TRANSIENTS = ("assumed", "measured")
#: the pair loops a run uses (:mod:`refsim.kernels`)
KERNELS = ("numpy", "compiled", "auto")
#: the start-up transient an until-steady run may leave in its average, relative to ``v_av``, per unit
#: of ``rtol`` (0.75 % at the default rtol 0.03): so small against the error bar that it cannot matter,
#: and a loose rtol does not pay for a tight one's wait
TRANSIENT_PER_RTOL = 0.25


#: how a scene that names no method finds the default one: the registry (a layer above) installs
#: :func:`refsim.registry.default_method` here when it loads (:func:`set_default_method`), so this
#: module never imports it
_DEFAULT_METHOD: list = [lambda: None]


def set_default_method(provider) -> None:
    """Install ``provider() -> str | None``, the name a :class:`Scene` without ``method`` takes."""
    _DEFAULT_METHOD[0] = provider


@dataclass(frozen=True)
class Scene:
    """A square channel of side w: periodic in x, two rows of fixed particles as each wall in y.

    Attributes
    ----------
    method : str
        Name of an installed method (``refsim methods``).  Omitted (None): the default method, the one
        whose plugin declares it so (:func:`refsim.registry.default_method`; the built-ins: PD),
        resolved when the scene is made, so that a scene always names its method (``result.json``
        and the checkpoint's scene hash see the name).
    concentration : float
        Proppant area fraction c of eq. (29), 0 <= c <= 0.5.
    n_particles : int
        Approximate number of lattice sites N (the fluid lattice is round(sqrt N) on a side);
        the method scales its parameters to N by eqs. (21)-(28).
    seed : int
        Seed of the random proppant placement and thermal velocities.
    steps, time : int or float, optional
        Run length (at most one of them).  Without either the run stops at steady state
        once ``v_av`` is known to ``rtol`` (or at ``max_time``).
    until_steady : bool
        Stop at steady state with relative standard error ``rtol`` (default when no length given).
    rtol : float
        Asked relative standard error of ``v_av`` (hence of ``mu_eff``).
    max_time : float, optional
        Cap on simulated time for ``until_steady`` (method default if omitted).
    init : {"poiseuille", "rest", "suspension"}
        Start profile: the pure-fluid Poiseuille profile (9) (the paper's), rest, or the
        Poiseuille profile of the suspension viscosity predicted by fit (34).
    profile_every : int, optional
        Keep a velocity-profile snapshot every K steps.
    snapshots_every : int, optional
        Keep a frame every K steps for ``refsim animate`` (``DIR/frames.npz``): the disks' centres,
        angles and angular velocities and the fluid velocity on a grid, float32, at most
        :data:`refsim.observers.MAX_FRAMES_MB` MB (a larger K is asked for, before any work).
    body_force : float, optional
        Body force g per unit mass along x; the method's default (31)/(32) scaled to N if omitted.
    dt : float, optional
        Time step; the method chooses from its stability limits if omitted.
    dt_factor : float, optional
        Time step as a fraction of t* (the paper: 0.01 for PD, 0.02 for SPH).
    radius_ratio : float
        Proppant radius over box side, R/w (the paper: 1/20).
    density_ratio : float
        Proppant to fluid density, rho_p/rho_f (the paper: 2).
    n_layers : int
        Number of equal layers of the velocity profile.
    proppant : list of [x, y], optional
        Explicit proppant centres (overrides the random placement; c follows from it).
    viscosity_model : {"fit34", "einstein"}
        Suspension viscosity model used by the analytic method and the ``suspension`` start.
    start_mu_rel : float, optional
        With ``init = "suspension"``: the relative viscosity mu_s / mu_f whose Poiseuille profile
        the run starts from, instead of ``viscosity_model``'s (e.g. mu_rel measured at a coarser
        R/a); methods then bound the start-up transient by a smaller initial mismatch.
    carrier : {"newtonian", "power-law"}
        Rheology of the carrier fluid: Newtonian (the paper's), or the power law (8)
        ``mu = M gamma_dot^(n - 1)`` (methods that prescribe a viscosity: SPH, analytic at c = 0).
    behavior_index : float
        n of (8) for ``carrier = "power-law"`` (1 = Newtonian), 0.3 <= n <= 2.
    consistency : float, optional
        M of (8) for ``carrier = "power-law"``; the method's default makes the wall viscosity
        equal the Newtonian one at the default body force.
    transient : {"assumed", "measured"}
        How an until-steady run knows its start-up transient is over: ``"assumed"`` (default),
        at the method's ``min_time``, a bound set before the run for the slowest decay and the
        largest mismatch the scene allows; ``"measured"``, where the decay fitted to the run's own
        centre-of-mass velocity (:func:`refsim.analysis.relaxation_end`) has left at most
        ``rtol / 4`` of ``v_av`` (the method's bound while the series is too short to tell).
    kernel : {"auto", "numpy", "compiled"}
        Which pair loops run (:mod:`refsim.kernels`): the NumPy ones (the reference), their compiled
        twins (numba, the ``fast`` extra; the same numbers to round-off), or ``"auto"`` (default):
        compiled when numba imports.  ``result.json`` says which ran (``kernel``).
    """

    method: str | None = None
    concentration: float = 0.0
    n_particles: int = 2500
    seed: int = 0
    steps: int | None = None
    time: float | None = None
    until_steady: bool = False
    rtol: float = 0.03
    max_time: float | None = None
    init: str = "poiseuille"
    profile_every: int | None = None
    snapshots_every: int | None = None
    body_force: float | None = None
    dt: float | None = None
    dt_factor: float | None = None
    radius_ratio: float = 0.05
    density_ratio: float = 2.0
    n_layers: int = 20
    proppant: tuple | None = None
    viscosity_model: str = "fit34"
    start_mu_rel: float | None = None
    carrier: str = "newtonian"
    behavior_index: float = 1.0
    consistency: float | None = None
    transient: str = "assumed"
    kernel: str = "auto"

    def __post_init__(self) -> None:
        if self.method is None:                       # the default method: resolved now, never later
            object.__setattr__(self, "method", _DEFAULT_METHOD[0]())

    def to_dict(self) -> dict:
        d = asdict(self)
        if d["proppant"] is not None:
            d["proppant"] = [list(map(float, p)) for p in d["proppant"]]
        return d

    def replace(self, **kw) -> "Scene":
        return replace(self, **kw)


FIELD_NAMES = tuple(f.name for f in fields(Scene))


def _num(name, v, lo=None, hi=None, *, integer=False, lo_open=False, optional=False, allowed=None):
    if v is None:
        if optional:
            return None
        raise SceneError(name, v, "a value is required")
    if isinstance(v, (bool, np_bool)) or not isinstance(v, numbers.Real) or \
            (integer and not isinstance(v, numbers.Integral) and not float(v).is_integer()):
        raise SceneError(name, v, allowed or ("an integer" if integer else "a number"))
    if not math.isfinite(float(v)):
        raise SceneError(name, v, allowed or "a finite number")
    ok = True
    if lo is not None:
        ok &= (v > lo) if lo_open else (v >= lo)
    if hi is not None:
        ok &= v <= hi
    if not ok:
        rng = f"{'(' if lo_open else '['}{lo if lo is not None else '-inf'}, {hi if hi is not None else 'inf'}]"
        raise SceneError(name, v, allowed or f"a {'integer' if integer else 'number'} in {rng}")
    return int(v) if integer else float(v)


#: the smallest body force a scene may ask for (a decade below PD's default at the largest N, 8.6e-7):
#: far smaller forces drive a flow lost in rounding noise (1e-300 gave SPH mu_eff = 5.7e-266)
MIN_BODY_FORCE = 1e-8


def validate(scene: Scene, methods=None) -> Scene:
    """Check every field of ``scene``; return a normalised copy or raise :class:`SceneError`.

    ``methods`` is the list of installed method names (checked if given).
    """
    s = scene
    if not isinstance(s.method, str) or not s.method:
        raise SceneError("method", s.method, "a method name (see `refsim methods`)" + (
            "; no installed plugin declares a default method" if s.method is None else ""))
    if methods is not None and s.method not in methods:
        raise SceneError("method", s.method, f"one of {', '.join(sorted(methods))}")
    kw = dict(
        concentration=_num("concentration", s.concentration, 0.0, 0.5),
        n_particles=_num("n_particles", s.n_particles, 64, 4_000_000, integer=True),
        seed=_num("seed", s.seed, 0, 2**63 - 1, integer=True),
        steps=_num("steps", s.steps, 1, 10**9, integer=True, optional=True),
        time=_num("time", s.time, 0.0, 1e9, lo_open=True, optional=True),
        rtol=_num("rtol", s.rtol, 1e-4, 0.5),
        max_time=_num("max_time", s.max_time, 0.0, 1e9, lo_open=True, optional=True),
        profile_every=_num("profile_every", s.profile_every, 1, 10**9, integer=True, optional=True),
        snapshots_every=_num("snapshots_every", s.snapshots_every, 1, 10**9, integer=True, optional=True),
        body_force=_num("body_force", s.body_force, MIN_BODY_FORCE, 1.0, optional=True,
                        allowed=f"a number in [{MIN_BODY_FORCE:g}, 1] (a smaller force drives a flow lost in the "
                        "rounding noise of the velocities: mu_eff would be noise)"),
        dt=_num("dt", s.dt, 0.0, 100.0, lo_open=True, optional=True),
        dt_factor=_num("dt_factor", s.dt_factor, 0.0, 1.0, lo_open=True, optional=True),
        radius_ratio=_num("radius_ratio", s.radius_ratio, 0.0, 0.25, lo_open=True),
        density_ratio=_num("density_ratio", s.density_ratio, 0.0, 100.0, lo_open=True),
        n_layers=_num("n_layers", s.n_layers, 2, 1000, integer=True),
        start_mu_rel=_num("start_mu_rel", s.start_mu_rel, 1.0, 100.0, optional=True),
        behavior_index=_num("behavior_index", s.behavior_index, 0.3, 2.0),
        consistency=_num("consistency", s.consistency, 0.0, 1e6, lo_open=True, optional=True),
    )
    if s.carrier not in CARRIERS:
        raise SceneError("carrier", s.carrier, f"one of {', '.join(CARRIERS)}")
    if s.carrier == "newtonian" and (kw["behavior_index"] != 1.0 or kw["consistency"] is not None):
        field = "behavior_index" if kw["behavior_index"] != 1.0 else "consistency"
        raise SceneError(field, getattr(s, field), 'only with carrier = "power-law" (the Newtonian carrier has n = 1)')
    if s.start_mu_rel is not None and s.init != "suspension":
        raise SceneError("start_mu_rel", s.start_mu_rel, "only with init = suspension (the start it sets)")
    if not isinstance(s.until_steady, bool):
        raise SceneError("until_steady", s.until_steady, "true or false")
    if s.steps is not None and s.time is not None:
        raise SceneError("time", s.time, "give steps or time, not both")
    if s.until_steady and (s.steps is not None or s.time is not None):
        raise SceneError("until_steady", s.until_steady, "not together with steps or time")
    if s.dt is not None and s.dt_factor is not None:
        raise SceneError("dt_factor", s.dt_factor, "give dt or dt_factor, not both")
    if s.transient not in TRANSIENTS:
        raise SceneError("transient", s.transient, f"one of {', '.join(TRANSIENTS)}")
    check_kernel(s.kernel)      # whether it can run here: refsim.kernels.resolve (refsim.make_scene calls it)
    if s.transient == "measured" and (s.steps is not None or s.time is not None):
        raise SceneError("transient", s.transient, "measured only for a run until steady (a run of fixed steps "
                         "or time averages its whole length: leave out steps and time, or the transient)")
    if s.init not in INITS:
        raise SceneError("init", s.init, f"one of {', '.join(INITS)}")
    if s.viscosity_model not in ("fit34", "einstein"):
        raise SceneError("viscosity_model", s.viscosity_model, "one of fit34, einstein")
    prop = s.proppant
    if prop is not None:
        prop = _proppant(prop, kw["radius_ratio"])
    kw["proppant"] = prop
    return replace(s, **kw)


def check_kernel(kernel) -> str:
    """``kernel`` if it is one of :data:`KERNELS`, else a :class:`SceneError`; whether the compiled twins
    can run here is :func:`refsim.kernels.resolve`'s to say (which checks the name by this first)."""
    if not isinstance(kernel, str) or kernel not in KERNELS:
        raise SceneError("kernel", kernel, f"one of {', '.join(KERNELS)}")
    return kernel


def max_disks(radius_ratio: float) -> int:
    """The most disks of radius ``R = radius_ratio * w`` that fit without overlap in the w x w channel:
    no packing is denser than the hexagonal one (area fraction pi / sqrt 12), so
    ``N_p pi R^2 <= pi w^2 / sqrt 12``."""
    return int(1.0 / (math.sqrt(12.0) * radius_ratio ** 2) + 1e-9)


def _proppant(prop, radius_ratio: float) -> tuple:
    """Explicit disk centres as a tuple of ``(x, y)`` floats: a list of [x, y] pairs of finite numbers
    (a string is no pair of coordinates: ``["12", "34"]`` is refused, not read as (1, 2), (3, 4)),
    at most :func:`max_disks` of them (counted before any is read)."""
    def coord(v):
        if isinstance(v, (bool, np_bool)) or not isinstance(v, numbers.Real) or not math.isfinite(float(v)):
            raise ValueError(v)
        return float(v)
    allowed = "a list of [x, y] pairs of finite numbers"
    if isinstance(prop, (str, bytes)) or not hasattr(prop, "__len__"):
        raise SceneError("proppant", prop, allowed)
    if len(prop) > max_disks(radius_ratio):
        raise SceneError("proppant", f"<a list of {len(prop)} disks>", f"at most {max_disks(radius_ratio)} disks "
                         f"of radius_ratio = {radius_ratio:g} (more do not fit in the channel without overlap)")
    try:
        if any(isinstance(p, (str, bytes)) or len(p) != 2 for p in prop):
            raise ValueError(prop)
        return tuple((coord(p[0]), coord(p[1])) for p in prop)
    except (TypeError, ValueError, IndexError, KeyError):
        raise SceneError("proppant", prop, allowed) from None


def scene_from_mapping(data: dict, **overrides) -> Scene:
    """Build a scene from a mapping (e.g. parsed TOML), rejecting unknown keys."""
    if not isinstance(data, dict):
        raise SceneError("scene", data, "a table of fields")
    data = {**data, **{k: v for k, v in overrides.items() if v is not None}}
    for k in data:
        if k not in FIELD_NAMES:
            raise SceneError(k, data[k], f"a known field: {', '.join(FIELD_NAMES)}")
    return Scene(**data)


#: a scene file is a few hundred bytes; anything past this is not one (e.g. /dev/zero)
MAX_SCENE_BYTES = 1 << 20


def load_scene(path) -> Scene:
    """Read a scene from a TOML file (top-level keys or a ``[scene]`` table).

    ``path`` must be a str or path-like naming a regular file of at most :data:`MAX_SCENE_BYTES`
    (an integer would be opened as a file descriptor: ``load_scene(1)`` would read, then close,
    stdout)."""
    import os
    from pathlib import Path
    if not isinstance(path, (str, os.PathLike)):
        raise SceneError("scene file", path, "a path (str or os.PathLike) to a TOML file")
    p = Path(path)
    if p.exists() and not p.is_file():
        raise SceneError("scene file", str(path), "a regular TOML file (this is a folder or a device)")
    try:
        with open(p, "rb") as fh:
            raw = fh.read(MAX_SCENE_BYTES + 1)
        if len(raw) > MAX_SCENE_BYTES:
            raise SceneError("scene file", str(path), f"a TOML file of at most {MAX_SCENE_BYTES} bytes")
        data = tomllib.loads(raw.decode("utf-8"))
    except PermissionError:
        raise SceneError("scene file", str(path), "a readable TOML file (permission denied)") from None
    except FileNotFoundError:
        raise SceneError("scene file", str(path), "an existing TOML file") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise SceneError("scene file", str(path), f"valid TOML ({exc})") from None
    if set(data) == {"scene"}:
        data = data["scene"]
    return scene_from_mapping(data)


def saved_scene(scene: dict) -> dict:
    """A scene dict as saved by any refsim version, completed with today's defaults for the fields
    added since (a new field's default keeps the old behaviour), so that a committed study stays
    done when :class:`refsim.Scene` grows."""
    import json
    from dataclasses import asdict
    return json.loads(json.dumps({**asdict(Scene()), **scene}))
