"""The plugin manager and the registries built from it."""
from __future__ import annotations

import time
from typing import TYPE_CHECKING

import pluggy

from . import hookspecs, kernels
from .scene import set_default_method

if TYPE_CHECKING:
    from .presets import MethodPresets
    from .scene import Scene

_PM = None


class PluginError(RuntimeError):
    """A plugin is broken or two plugins register the same name."""


def get_plugin_manager(*, refresh: bool = False) -> pluggy.PluginManager:
    """Return the plugin manager with every ``refsim`` entry point loaded (built on first use)."""
    global _PM
    if _PM is None or refresh:
        pm = pluggy.PluginManager("refsim")
        pm.add_hookspecs(hookspecs)
        from . import builtin
        pm.register(builtin, name="refsim-core")
        pm.load_setuptools_entrypoints("refsim")
        _PM = pm
    return _PM


def register(plugin, name: str | None = None) -> None:
    """Register a plugin object or module at run time (e.g. from a test or a notebook)."""
    pm = get_plugin_manager()
    if not pm.is_registered(plugin):
        pm.register(plugin, name=name)


def unregister(plugin) -> None:
    pm = get_plugin_manager()
    if pm.is_registered(plugin):
        pm.unregister(plugin)


def _collect(hook_name: str, key: str = "name") -> dict:
    """``{obj.<key>: (obj, plugin_name)}`` of what every plugin returns from hook ``hook_name``."""
    pm = get_plugin_manager()
    hook = getattr(pm.hook, hook_name)
    found: dict = {}
    for impl in hook.get_hookimpls():
        plugin_name = pm.get_name(impl.plugin) or getattr(impl.plugin, "__name__", "?")
        for cls in impl.function() or []:
            name = getattr(cls, key, None)
            if not isinstance(name, str) or not name:
                raise PluginError(f"plugin {plugin_name!r} registered {cls!r} without a {key!r}")
            if name in found and found[name][0] is not cls:
                raise PluginError(f"name {name!r} is registered twice: by plugin {found[name][1]!r} "
                                  f"and by plugin {plugin_name!r}")
            found[name] = (cls, plugin_name)
    return found


def methods() -> dict:
    """``{name: (MethodClass, plugin_name)}`` of every installed method."""
    return _collect("refsim_register_methods")


def force_models() -> dict:
    return _collect("refsim_register_force_models")


def integrators() -> dict:
    return _collect("refsim_register_integrators")


def thermostats() -> dict:
    return _collect("refsim_register_thermostats")


def presets() -> dict[str, MethodPresets]:
    """``{method: MethodPresets}`` of every installed plugin (hook ``refsim_register_presets``,
    :mod:`refsim.presets`), in the order the core's verbs list methods: by ``rank``, then name."""
    from .presets import MethodPresets
    found = _collect("refsim_register_presets", key="method")
    installed = methods()
    for name, (p, plugin_name) in found.items():
        if not isinstance(p, MethodPresets):
            raise PluginError(f"plugin {plugin_name!r} returned {p!r} from refsim_register_presets, not a "
                              "refsim.presets.MethodPresets")
        if name not in installed:
            raise PluginError(f"plugin {plugin_name!r} offers presets of method {name!r}, which no plugin registers")
    return {name: p for name, (p, _) in sorted(found.items(), key=lambda kv: (kv[1][0].rank, kv[0]))}


def default_method() -> str | None:
    """The method of a scene that names none (:attr:`refsim.Scene.method`): the one whose
    :class:`~refsim.presets.MethodPresets` says ``default`` (None when none does)."""
    named = [name for name, p in presets().items() if p.default]
    if len(named) > 1:
        raise PluginError(f"methods {' and '.join(map(repr, named))} are both declared the default method "
                          "(MethodPresets.default): uninstall one of their plugins")
    return named[0] if named else None


set_default_method(default_method)


def warm_up() -> float:
    """Compile (or load from numba's on-disk cache) every compiled twin on a tiny input: the core's
    (:func:`refsim.kernels.warm_up`) and each installed method's (its
    :attr:`refsim.presets.MethodPresets.warm_up`); returns the seconds it took (the first-call cost
    ``refsim bench`` reports apart from the step time)."""
    t0 = time.perf_counter()
    kernels.warm_up()
    for p in presets().values():
        if p.warm_up is not None:
            p.warm_up()
    return time.perf_counter() - t0


def get_method(method):
    """A :class:`~refsim.interfaces.Method` instance from a name or a class."""
    from .interfaces import Method
    from .scene import SceneError
    if isinstance(method, type) and issubclass(method, Method):
        return method()
    if isinstance(method, Method):
        return method
    table = methods()
    if method not in table:
        raise SceneError("method", method, f"one of {', '.join(sorted(table)) or '(none installed)'}")
    return table[method][0]()


def label(name: str) -> str:
    """The installed method's :attr:`~refsim.interfaces.Method.label` (its name if it has none)."""
    cls = methods().get(name, (None,))[0]
    return getattr(cls, "label", "") or name


def color(name: str, k: int = 0) -> str:
    """The installed method's plot colour, else colour ``C<k>`` of matplotlib's cycle."""
    cls = methods().get(name, (None,))[0]
    return getattr(cls, "color", None) or f"C{k}"


def particle_methods() -> list:
    """Names of the installed methods that simulate particles (not closed forms)."""
    return sorted(n for n, (cls, _) in methods().items() if not cls.closed_form())


def make_scene(scene=None, **fields) -> Scene:
    """A validated :class:`~refsim.scene.Scene` from a Scene, a TOML path, or keyword fields: the core's
    checks of every field (:func:`refsim.scene.validate`; a scene without ``method`` runs
    :func:`default_method`), whether its pair kernel can run here (:func:`refsim.kernels.resolve`: numba
    missing for ``kernel = "compiled"`` is refused before any work), then the installed method's (its
    carriers and :meth:`~refsim.interfaces.Method.validate`).  ``refsim.make_scene`` is this function.

    ``particles=`` is accepted as an alias of ``n_particles``.
    """
    from .kernels import resolve
    from .scene import Scene, SceneError, load_scene, scene_from_mapping, validate
    if "particles" in fields:
        fields["n_particles"] = fields.pop("particles")
    given = {k: v for k, v in fields.items() if v is not None}
    scene_from_mapping(given)  # rejects unknown keywords
    if scene is None:
        sc = Scene(**given)
    else:
        sc = (scene if isinstance(scene, Scene) else load_scene(scene)).replace(**given)
    sc = validate(sc, methods=list(methods()))
    if sc.kernel == "compiled":     # numba missing: refused before any work ("auto" imports no numba here)
        resolve(sc.kernel)
    method = get_method(sc.method)
    if sc.carrier not in method.carriers:
        raise SceneError("carrier", sc.carrier,
                         f"{' or '.join(method.carriers)} (the carriers method {sc.method} can simulate)")
    method.validate(sc)
    return sc
