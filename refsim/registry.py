"""The plugin manager and the registries built from it."""
from __future__ import annotations

from typing import TYPE_CHECKING

import pluggy

from . import hookspecs

if TYPE_CHECKING:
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


def _collect(hook_name: str) -> dict:
    pm = get_plugin_manager()
    hook = getattr(pm.hook, hook_name)
    found: dict = {}
    for impl in hook.get_hookimpls():
        plugin_name = pm.get_name(impl.plugin) or getattr(impl.plugin, "__name__", "?")
        for cls in impl.function() or []:
            name = getattr(cls, "name", None)
            if not isinstance(name, str) or not name:
                raise PluginError(f"plugin {plugin_name!r} registered {cls!r} without a 'name'")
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
    checks of every field (:func:`refsim.scene.validate`), then the installed method's (its carriers
    and :meth:`~refsim.interfaces.Method.validate`).  ``refsim.make_scene`` is this function.

    ``particles=`` is accepted as an alias of ``n_particles``.
    """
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
    method = get_method(sc.method)
    if sc.carrier not in method.carriers:
        raise SceneError("carrier", sc.carrier,
                         f"{' or '.join(method.carriers)} (the carriers method {sc.method} can simulate)")
    method.validate(sc)
    return sc
