"""Built-in refsim plugin: the `sph` method (stub until implemented)."""
from refsim import hookimpl
from refsim.interfaces import Method


class SPHMethod(Method):
    name = "sph"
    description = "(not implemented yet)"

    def build(self, scene, rng):
        raise NotImplementedError("sph is not implemented yet")


@hookimpl
def refsim_register_methods():
    return [SPHMethod]
