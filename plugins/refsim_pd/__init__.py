"""Built-in refsim plugin: the `pd` method (stub until implemented)."""
from refsim import hookimpl
from refsim.interfaces import Method


class PDMethod(Method):
    name = "pd"
    description = "(not implemented yet)"

    def build(self, scene, rng):
        raise NotImplementedError("pd is not implemented yet")


@hookimpl
def refsim_register_methods():
    return [PDMethod]
