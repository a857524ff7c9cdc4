"""The verification kit run over everything in the plugin registry (new plugins are tested for free)."""
import numpy as np
import pytest
from hypothesis import given, settings

from refsim import registry, testing
from refsim.forces import SplineForce, spline_forces_plain

FORCE_MODELS = sorted(registry.force_models().items())
INTEGRATORS = sorted(registry.integrators().items())


@pytest.mark.property
@pytest.mark.parametrize("name,entry", FORCE_MODELS, ids=[n for n, _ in FORCE_MODELS])
def test_registered_force_models_pass_the_kit(name, entry):
    cls, _plugin = entry
    testing.check_force_model(cls.example())


@pytest.mark.property
@pytest.mark.parametrize("name,entry", INTEGRATORS, ids=[n for n, _ in INTEGRATORS])
def test_registered_integrators_are_time_reversible(name, entry):
    testing.check_time_reversibility(entry[0])


@pytest.mark.property
@settings(max_examples=25)
@given(testing.configurations(SplineForce(a=1.0, f=1.0, cutoff=2.1, kinds=((0, 0), (0, 1), (1, 1)))))
def test_spline_fast_equals_plain(cfg):
    """Vectorized (14) equals the readable double loop to 1e-12 relative."""
    state, box = cfg
    m = SplineForce(a=1.0, f=1.0, cutoff=2.1, kinds=((0, 0), (0, 1), (1, 1)))
    fast = testing.total_force(m, state, box)
    plain = spline_forces_plain(state.x, 1.0, 1.0, 2.1, box)
    assert np.allclose(fast, plain, rtol=0, atol=1e-12 * max(np.abs(plain).max(), m.f))
