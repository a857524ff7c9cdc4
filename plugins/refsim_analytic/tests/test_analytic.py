"""The closed-form `analytic` method (plugins/refsim_analytic): Poiseuille flow (9)-(12) of a
Newtonian suspension of viscosity mu_s(c) by Einstein (1) or the fit (34), in the fluid of the
method it names (`fluid_of`, SPH by default, asked through the registry)."""
import numpy as np
import pytest

import refsim
from refsim import theory
from refsim.registry import get_method
from refsim_analytic.method import AnalyticMethod


@pytest.mark.parametrize("c,model", [(0.0, "fit34"), (0.15, "fit34"), (0.3, "einstein"), (0.3, "fit34")])
def test_mu_eff_is_the_model_viscosity_and_v_av_is_10(c, model):
    """mu_eff by (12) from the closed-form v_av (10) is mu_s(c) = mu_0 mu_rel(c) to round-off, with
    mu_0 the SPH fluid's viscosity; Einstein in 2D is 1 + 2c."""
    r = refsim.run(method="analytic", concentration=c, viscosity_model=model, n_particles=1600)
    mu0 = get_method("sph").parameters(refsim.make_scene(method="sph", n_particles=1600)).mu0
    want = mu0 * (1 + 2 * c if model == "einstein" else float(theory.fit34(c)))
    assert r.mu_eff == pytest.approx(want, rel=1e-12)
    assert r.v_av == pytest.approx(r.f_p * r.channel_width ** 2 / (12 * want), rel=1e-12)


def test_the_profile_is_the_layer_average_of_the_parabola_9():
    """Each layer's velocity is the exact mean of (9) over the layer: their mean is v_av (10), and at
    fine layers the values are the parabola f_p / (2 mu) y (w - y) at the layer centres."""
    r = refsim.run(method="analytic", concentration=0.0, n_particles=1600, n_layers=400)
    y, v = np.asarray(r.profile["y"]), np.asarray(r.profile["v"])
    w, mu = r.channel_width, r.mu_eff
    assert np.mean(v) == pytest.approx(r.v_av, rel=1e-12)
    exact = r.f_p / (2 * mu) * y * (w - y)
    assert np.max(np.abs(v - exact)) < 1e-4 * exact.max()


def test_its_fluid_is_the_named_method_and_a_method_without_parameters_is_refused():
    sc = refsim.make_scene(method="analytic", n_particles=900)
    assert AnalyticMethod().fluid_parameters(sc).mu0 == get_method("sph").parameters(sc).mu0
    with pytest.raises(refsim.SceneError, match="parameters"):
        AnalyticMethod(fluid_of="no-such-method").fluid_parameters(sc)
