from refsim.interfaces import Method


class AnalyticMethod(Method):
    name = "analytic"
    description = "(not implemented yet)"

    def build(self, scene, rng):
        raise NotImplementedError
