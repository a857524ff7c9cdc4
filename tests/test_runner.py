"""The shared run loop: stopping rules, checkpoint/resume to the bit, divergence watch."""
import numpy as np
import pytest

from refsim.runner import run_method

import refsim
from refsim import runner
from refsim.simulation import DivergenceError, Simulation

from toys import Toy  # the toy method, shared with the other runner tests


def scene(**kw):
    base = dict(method="toy", concentration=0.1, n_particles=400, seed=3, steps=600)
    base.update(kw)
    return refsim.validate(refsim.Scene(**base))


def test_resume_is_bit_identical(tmp_path, monkeypatch):
    ref = run_method(Toy(), scene())
    run = runner.start_run(Toy(), scene())
    calls = {"n": 0}
    orig = Simulation.run

    def crashing(self, n, *a, **k):
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt("simulated crash")
        return orig(self, n, *a, **k)

    monkeypatch.setattr(Simulation, "run", crashing)
    with pytest.raises(KeyboardInterrupt):
        run.advance(checkpoint_dir=tmp_path, checkpoint_every=200)
    monkeypatch.setattr(Simulation, "run", orig)
    assert (tmp_path / runner.CHECKPOINT).exists()
    back = runner.load_checkpoint(tmp_path, method=Toy())   # not installed: the caller names it
    assert back.sim.step_count == 400
    res = runner.resume_run(back, out=tmp_path)
    assert res.steps == ref.steps == 600
    assert res.v_av == ref.v_av and res.v_av_stderr == ref.v_av_stderr
    np.testing.assert_array_equal(res.series["com_velocity"], ref.series["com_velocity"])
    assert res.profile == ref.profile
    assert not (tmp_path / runner.CHECKPOINT).exists()
    assert (tmp_path / "result.json").exists()


def test_fixed_time_and_steady_stop():
    r = run_method(Toy(), scene(steps=None, time=3.0))
    assert r.steps == int(np.ceil(3.0 / r.dt - 1e-9))
    r = run_method(Toy(), scene(steps=None, until_steady=True, rtol=0.5, max_time=20.0))
    assert r.time <= 20.0 + r.dt and r.stopped_because


def _sim(**kw):
    sim = Toy().build(scene(**kw), np.random.default_rng(0))
    sim.watch_every = 5
    return sim


@pytest.mark.parametrize("provoke,word", [
    (lambda s: s.state.v.__setitem__((0, 0), np.nan), "NaN"),
    (lambda s: s.state.v.__setitem__((0, 0), 1e3), "speed"),
    (lambda s: s.state.x.__setitem__((0, 1), -50.0), "wall"),
])
def test_divergence_caught_within_a_few_steps(provoke, word):
    sim = _sim(concentration=0.0)
    sim.run(10)
    good = sim.state.x.copy()
    provoke(sim)
    with pytest.raises(DivergenceError, match=word) as e:
        sim.run(10)
    assert e.value.step <= 20 and 0 in e.value.particles or word == "NaN"
    assert sim.step_count == 10
    np.testing.assert_array_equal(sim.state.x, good)


def test_proppant_overlap_caught():
    sim = _sim(concentration=0.0, proppant=[(10.0, 20.0), (30.0, 20.0)])
    sim.run(5)
    sim.bodies.pos[1] = sim.bodies.pos[0] + [0.5, 0.0]
    sim.bodies.place(sim.state, sim.box)
    with pytest.raises(DivergenceError, match="overlap"):
        sim.run(5)


def test_diverging_run_from_cli_is_one_line(tmp_path, capsys, monkeypatch):
    from refsim import cli, registry
    import types
    mod = types.SimpleNamespace(refsim_register_methods=refsim.hookimpl(lambda: [Toy]))
    registry.register(mod, name="toy-plugin")
    try:
        orig = Toy.build

        def bad_build(self, sc, rng):
            sim = orig(self, sc, rng)
            sim.integrator.dt *= 200.0     # far beyond the leap-frog limit
            return sim
        monkeypatch.setattr(Toy, "build", bad_build)
        rc = cli.main(["run", "--method", "toy", "--particles", "400", "--steps", "500", "--quiet",
                       "--out", str(tmp_path / "o")])
        err = capsys.readouterr().err
        assert rc == 3 and "diverged at step" in err and "likely cause" in err
        assert not (tmp_path / "o" / "result.json").exists()
    finally:
        registry.unregister(mod)


class ToyRelax(Toy):
    """Toy with a declared slowest relaxation time (the method's ``relaxation_time``)."""
    name = "toy"
    info_extra = {"relaxation_time": 3.0}


def test_steady_window_starts_after_min_time_and_spans_two_relaxation_times():
    """The average never reaches into the method's transient bound (min_time = 5) and a steady
    stop needs a window of at least tau = 3: a shorter one cannot show the slow mode's variance."""
    r = run_method(ToyRelax(), scene(steps=None, until_steady=True, rtol=0.5, max_time=40.0))
    assert r.steady_from_time >= 5.0 - 1e-9
    assert r.stopped_because.startswith("steady state")
    assert r.time - r.steady_from_time >= 3.0
    run = runner.start_run(ToyRelax(), scene(steps=None, until_steady=True, rtol=0.5, max_time=40.0))
    run.sim.run(int(7.5 / run.sim.dt))
    _, start = run.steady_estimate()
    assert not run.window_long_enough(start)          # t = 7.5: at most 2.5 time units after min_time


def test_a_measured_transient_longer_than_the_methods_bound_delays_the_window():
    """``transient = "measured"``: the toy's velocity still relaxes (tau ~ 6, 45 % of v_av) past its
    declared min_time = 5; the fitted decay ends the transient later, and the steady window starts
    after that end, where the assumed rule (the default) searches from min_time."""
    kw = dict(steps=None, until_steady=True, rtol=0.5, max_time=40.0)
    assumed = run_method(ToyRelax(), scene(**kw))
    measured = run_method(ToyRelax(), scene(**kw, transient="measured"))
    assert assumed.transient == {"rule": "assumed", "end": 5.0, "min_time": 5.0}
    tr = measured.transient
    assert tr["rule"] == "measured" and tr["reading"] == "confident"
    assert tr["tau_ci"][0] <= tr["tau"] <= tr["tau_ci"][1]
    assert tr["end"] > tr["min_time"] == 5.0
    assert measured.steady_from_time >= tr["end"] - 1e-9
    # left after min_time: |A| exp(-5 / tau) is above rtol / 4 of v_av, so the end had to move
    assert abs(tr["amplitude"]) * np.exp(-5.0 / tr["tau"]) > 0.25 * 0.5
