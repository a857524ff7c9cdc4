"""Plugins: built-ins come through entry points; a plugin registered from a test shows up the same way."""
import types

import pytest

import refsim
from refsim import cli, registry
from refsim.interfaces import Method


def test_builtin_methods_listed(capsys):
    table = registry.methods()
    assert {"pd", "sph", "analytic"} <= set(table)
    assert cli.main(["methods"]) == 0
    out = capsys.readouterr().out
    for name in ("pd", "sph", "analytic"):
        assert any(line.split()[0] == name and "plugin" in line for line in out.splitlines())


def _plugin(name):
    class Dummy(Method):
        description = "a test method"

        def build(self, scene, rng):
            raise NotImplementedError

    Dummy.name = name
    mod = types.SimpleNamespace(refsim_register_methods=refsim.hookimpl(lambda: [Dummy]))
    return mod, Dummy


def test_plugin_registered_from_a_test_shows_up(capsys):
    mod, cls = _plugin("dummy-test")
    registry.register(mod, name="my_test_plugin")
    try:
        assert registry.methods()["dummy-test"] == (cls, "my_test_plugin")
        cli.main(["methods"])
        out = capsys.readouterr().out
        assert any(l.split()[0] == "dummy-test" and "my_test_plugin" in l for l in out.splitlines())
        assert registry.get_method("dummy-test").__class__ is cls
    finally:
        registry.unregister(mod)
    assert "dummy-test" not in registry.methods()


def test_duplicate_name_fails_loudly():
    mod, _ = _plugin("pd")
    registry.register(mod, name="impostor")
    try:
        with pytest.raises(registry.PluginError, match="registered twice"):
            registry.methods()
    finally:
        registry.unregister(mod)


def test_unknown_method_lists_the_names():
    with pytest.raises(refsim.SceneError, match="one of analytic, .*pd, .*sph"):
        registry.get_method("lbm")


def test_every_hook_is_documented():
    from refsim import hookspecs
    hooks = [n for n in dir(hookspecs) if n.startswith("refsim_")]
    assert hooks
    for n in hooks:
        assert len((getattr(hookspecs, n).__doc__ or "").strip()) > 40, n
