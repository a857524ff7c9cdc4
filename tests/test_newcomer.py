"""What a newcomer meets (issue 17): the method -> runner contract checked when ``build`` returns,
kit messages that say what to fix, method-level kit checks over every registered method, a picture
from every run and ``refsim plot``, a progress line that says what the stopping rule waits for,
``stopping_rule`` in result.json, files that honour the umask, ``| head`` without a traceback, the
divergence message, and the small consistency points between docs, tutorials and code."""
from __future__ import annotations

import importlib.util
import io
import json
import os
import re
import shlex
import subprocess
import sys
import warnings
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

import refsim
import toys
from refsim import cli, registry, runner, testing
from refsim.forces import SplineForce
from refsim.simulation import DivergenceError
from refsim.state import FLUID

ROOT = Path(__file__).resolve().parents[1]
PNG = b"\x89PNG\r\n\x1a\n"
METHODS = sorted(registry.methods())


# --------------------------------------------------------------------------- a small method of core pieces
class Toy(toys.Toy):
    """The toy channel of tests/toys.py with every key of the contract and a validate of its own."""
    name = "toy-newcomer"
    info_extra = {"default_max_time": 40.0, "relaxation_time": 3.0}

    def validate(self, scene):
        if scene.dt is not None and scene.dt > 1.0:
            raise refsim.SceneError("dt", scene.dt, "at most 1")


def toy(drop=(), **change):
    return type("ToyVariant", (Toy,), {"drop": tuple(drop), "info_extra": {**Toy.info_extra, **change}})()


def toy_scene(**kw):
    base = dict(method="toy-newcomer", concentration=0.0, n_particles=400, seed=3, steps=50)
    base.update(kw)
    return refsim.validate(refsim.Scene(**base))


# --------------------------------------------------------------------------- 2. the info contract
REQUIRED = [k for k, (when, *_r) in runner.INFO_CONTRACT.items() if when == "always"]


def test_required_keys_are_what_the_runner_and_the_watch_read():
    assert {"channel_width", "f_p", "density", "concentration", "n_proppant", "default_max_time", "min_time",
            "y_bounds"} == set(REQUIRED)
    assert runner.INFO_CONTRACT["relaxation_time"][0] == "recommended"
    assert runner.INFO_CONTRACT["overlap_tolerance"][0] == "with proppant"


@pytest.mark.parametrize("key", REQUIRED)
def test_a_missing_required_key_stops_the_run_before_any_step_naming_it(key):
    with pytest.raises(runner.MethodContractError) as e:
        runner.start_run(toy(drop=[key]), toy_scene())
    msg = str(e.value)
    assert e.value.key == key and f"lacks {key!r}" in msg and "toy-newcomer" in msg
    purpose = runner.INFO_CONTRACT[key][1]
    assert purpose in msg and "docs/plugins.md" in msg


@pytest.mark.parametrize("change, key", [
    ({"min_time": -1.0}, "min_time"), ({"y_bounds": (5.0, 1.0)}, "y_bounds"), ({"y_bounds": None}, "y_bounds"),
    ({"channel_width": float("nan")}, "channel_width"), ({"n_proppant": 1.5}, "n_proppant"),
    ({"relaxation_time": 0.0}, "relaxation_time"), ({"sample_every": 0}, "sample_every"),
    ({"speed_limit": float("inf")}, "speed_limit")])
def test_a_malformed_key_is_refused_with_what_is_wanted(change, key):
    with pytest.raises(runner.MethodContractError) as e:
        runner.start_run(toy(**change), toy_scene())
    assert e.value.key == key and "is not" in str(e.value)


def test_overlap_tolerance_is_required_with_rigid_bodies_only():
    with pytest.raises(runner.MethodContractError, match="overlap_tolerance.*rigid bodies"):
        runner.start_run(toy(drop=["overlap_tolerance"]), toy_scene(concentration=0.1))
    runner.start_run(toy(drop=["overlap_tolerance"]), toy_scene())      # c = 0: no bodies, not needed


def test_a_missing_relaxation_time_is_warned_about_and_none_declares_there_is_none():
    with pytest.warns(runner.MethodContractWarning, match="relaxation_time.*slow-mode floor"):
        runner.start_run(toy(drop=["relaxation_time"]), toy_scene())
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        runner.start_run(toy(relaxation_time=None), toy_scene())


def test_without_y_bounds_the_run_would_not_see_a_particle_through_a_wall():
    """Why y_bounds is required: the watch falls back on the box, which the wall rows fill, so a
    particle between the wall rows goes unseen (the issue's "the wall-crossing watch never fires")."""
    m = toy()
    sim = m.build(toy_scene(), np.random.default_rng(0))
    sim.watch()
    fl = np.nonzero(sim.state.kind == FLUID)[0][0]
    lo, hi = sim.info.y_bounds
    sim.state.x[fl, 1] = lo - 0.5 * (lo - sim.box.y_lo)           # inside the lower wall rows
    with pytest.raises(DivergenceError, match="wall"):
        sim.watch()
    sim.y_bounds = None                                             # the watch without the band
    sim.state.x[fl, 1] = lo - 0.5 * (lo - sim.box.y_lo)
    sim.watch()                                                     # unseen: hence the contract


def test_cli_names_the_missing_key_in_one_line_and_exits_1(tmp_path, capsys):
    from types import SimpleNamespace
    broken = toy(drop=["min_time"])
    plug = SimpleNamespace(refsim_register_methods=refsim.hookimpl(lambda: [type(broken)]))
    registry.register(plug, name="broken-toy")
    try:
        rc = cli.main(["run", "--method", "toy-newcomer", "--particles", "400", "--steps", "50", "--quiet",
                       "--out", str(tmp_path / "o")])
    finally:
        registry.unregister(plug)
    err = capsys.readouterr().err
    assert rc == 1 and err.count("\n") == 1
    assert err.startswith("refsim: error: method 'toy-newcomer' broke the runner's contract: RunInfo lacks 'min_time'")
    assert not (tmp_path / "o" / "result.json").exists()


def test_contract_errors_survive_a_process_pool():
    import pickle
    e = runner.MethodContractError("m", "min_time", "RunInfo lacks 'min_time'", "the transient")
    back = pickle.loads(pickle.dumps(e))
    assert str(back) == str(e) and back.key == "min_time" and back.method == "m"


# --------------------------------------------------------------------------- 3., 4. the kit
@pytest.mark.parametrize("name", METHODS)
def test_every_registered_method_passes_the_method_checks(name):
    testing.check_method(name)


def test_kit_message_names_check_quantity_tolerance_and_fix():
    class OneSided(SplineForce):
        name = "one-sided"

        def add_forces(self, state, pairs, sel):
            super().add_forces(state, pairs, sel)
            state.f[0] += 1e-3
            return 0.0

    with pytest.raises(testing.KitFailure) as e:
        testing.check_total_force_zero(OneSided.example())
    msg = str(e.value)
    assert msg.startswith("check_total_force_zero(one-sided) failed: |sum of all forces| = ")
    assert "allowed 1e-11 x sum |F|" in msg and "likely fix:" in msg and "accumulate_component" in msg

    class Leaky(SplineForce):
        name = "leaky"

        def add_forces(self, state, pairs, sel):
            pe = super().add_forces(state, pairs, sel)
            i, j, r = pairs.i[sel], pairs.j[sel], pairs.r[sel]
            far = r >= self.cutoff
            from refsim.forces import accumulate_component
            accumulate_component(state.f[:, 0], i[far], j[far], np.full(int(far.sum()), 1e-3))
            return pe

    with pytest.raises(testing.KitFailure, match=r"check_pair_antisymmetry\(leaky\) failed: force .* >= cutoff"):
        testing.check_pair_antisymmetry(Leaky.example())


def test_thermostat_check_message_and_sim_factory():
    from refsim.thermostat import StripeBerendsen

    class Lukewarm(StripeBerendsen):
        name = "lukewarm"

        def target(self, sim):
            return 0.5 * super().target(sim)

    model = SplineForce.example()
    factory = lambda: testing.make_sim(model, *testing.lattice_state(model, 12, np.random.default_rng(0),  # noqa: E731
                                                                     velocity=0.3))
    testing.check_thermostat(StripeBerendsen, factory)
    with pytest.raises(testing.KitFailure, match=r"(?s)check_thermostat\(lukewarm\).*allowed 1 \+- 0.05.*likely fix"):
        testing.check_thermostat(Lukewarm, factory)


def test_method_checks_catch_what_they_are_for():
    class Lax(Toy):
        def validate(self, scene):
            pass

    with pytest.raises(testing.KitFailure, match="check_method_validates.*accepted.*dt"):
        testing.check_method_validates(Lax(), toy_scene())

    class Global(Toy):
        def build(self, scene, rng):
            sim = super().build(scene, rng)
            sim.state.v[sim.state.kind == FLUID] += np.random.normal(0.0, 0.01, (int((sim.state.kind == FLUID).sum()), 2))
            return sim

    with pytest.raises(testing.KitFailure, match="check_method_reproducible.*differ"):
        testing.check_method_reproducible(Global(), toy_scene())
    with pytest.raises(testing.KitFailure, match="check_method_info.*lacks 'y_bounds'"):
        testing.check_method_info(toy(drop=["y_bounds"]), toy_scene())

    class Blind(Toy):
        def build(self, scene, rng):
            sim = super().build(scene, rng)
            sim.y_bounds = (-1e9, 1e9)          # well-formed, but not where the walls are
            return sim

    with pytest.raises(testing.KitFailure, match="check_method_watch.*through the upper wall"):
        testing.check_method_watch(Blind(), toy_scene())
    testing.check_method(Toy(), toy_scene())                    # and the honest one passes


# --------------------------------------------------------------------------- 5. a picture of every run
def _png(path):
    data = Path(path).read_bytes()
    return data.startswith(PNG) and len(data) > 5000


def test_refsim_run_draws_run_png_beside_the_result(tmp_path, capsys):
    out = tmp_path / "pd"
    assert cli.main(["run", "--method", "pd", "--particles", "400", "--steps", "200", "--quiet", "--out", str(out)]) == 0
    assert _png(out / "run.png") and (out / "result.json").exists()
    assert f"wrote {out / 'result.json'}, {out / 'run.png'}" in capsys.readouterr().out
    out2 = tmp_path / "np"
    assert cli.main(["run", "--method", "analytic", "--no-plot", "--out", str(out2)]) == 0
    assert (out2 / "result.json").exists() and not (out2 / "run.png").exists()


def test_with_proppant_the_disks_are_saved_and_drawn(tmp_path):
    out = tmp_path / "c"
    res = refsim.run(method="pd", concentration=0.15, n_particles=1024, seed=1, steps=20, out=out)
    back = refsim.Result.load(out)
    assert back.series["proppant_xy"].shape == (res.n_proppant, 2) and res.n_proppant > 0
    assert np.all(back.series["proppant_radius"] > 0)
    assert np.all((back.series["proppant_xy"][:, 1] > 0) & (back.series["proppant_xy"][:, 1] < res.channel_width))
    assert cli.main(["plot", str(out)]) == 0 and _png(out / "run.png")


def test_a_failure_to_draw_never_loses_the_result(tmp_path, monkeypatch, capsys):
    from refsim import plots

    def boom(*a, **k):
        raise RuntimeError("no fonts today")

    monkeypatch.setattr(plots, "run_summary", boom)
    out = tmp_path / "a"
    assert cli.main(["run", "--method", "analytic", "--out", str(out)]) == 0
    cap = capsys.readouterr()
    assert (out / "result.json").exists() and not (out / "run.png").exists()
    assert "could not draw" in cap.err and "no fonts today" in cap.err and "result is saved" in cap.err
    assert refsim.Result.load(out).method == "analytic"


def test_refsim_plot_draws_run_and_sweep_folders(tmp_path, capsys):
    from refsim import sweep as sw
    folder = tmp_path / "s"
    with ThreadPoolExecutor(1) as ex:
        rows = sw.sweep("analytic", [0.1, 0.2], 1, particles=[900], out=folder, executor=ex, progress=False)
    # the sweep rows carry mu_rel against the c = 0 reference (issue 17, point 7)
    assert {r["concentration"]: round(r["mu_rel"], 12) for r in rows} == {
        c: round(float(refsim.theory.fit34(c)), 12) for c in (0.0, 0.1, 0.2)}
    assert cli.main(["plot", str(folder)]) == 0
    assert _png(folder / "relative_viscosity.png")
    runs = sorted((folder / "runs").iterdir())
    assert len(runs) == 3 and all(_png(r / "run.png") for r in runs)
    (runs[0] / "run.png").unlink()
    assert cli.main(["plot", str(runs[0])]) == 0 and _png(runs[0] / "run.png")
    capsys.readouterr()
    assert cli.main(["plot", str(tmp_path)]) == 2
    assert "a run folder (holding result.json) or a sweep folder" in capsys.readouterr().err


# --------------------------------------------------------------------------- 6. the progress line
def _lines(res_or_run):
    return [x for x in res_or_run.getvalue().splitlines() if x]


def test_progress_at_a_steady_stop_says_steady_not_a_percentage():
    """The issue: a run that stopped at steady state ended at "79.4 %" of the max-time cap."""
    stream = io.StringIO()
    show = cli.common._progress_printer(stream, every=0.0, tty=False)
    texts = []
    res = runner.run_method(toy(), toy_scene(steps=None, until_steady=True, rtol=0.5, max_time=40.0),
                    progress=lambda run: (texts.append(run.progress_text()), show(run)))
    assert res.stopped_because.startswith("steady state")
    last = _lines(stream)[-1]
    assert last.startswith(f"done at t = {res.time:.4g} (step {res.steps}): steady state with relative standard error")
    assert "%" not in last and "<= rtol 0.5" in last
    assert texts[0].startswith("t = ") and "start-up transient, averaging from t = 5 (min_time)" in texts[0]
    assert "ETA" in texts[0] and "cap t = 40" in texts[0]


def test_progress_shows_the_error_against_rtol_and_what_else_is_missing():
    run = runner.start_run(toy(), toy_scene(steps=None, until_steady=True, rtol=0.001, max_time=40.0))
    run.sim.run(int(6.0 / run.sim.dt))                 # past min_time = 5, window shorter than tau = 3
    run.wall_seconds = 1.0
    assert not run.check_steady()
    text = run.progress_text()
    assert re.search(r"relative standard error [0-9.e-]+, asked rtol 0.001 \(window from t = ", text)
    assert "waiting for a window of one relaxation time" in text
    assert "A/sqrt(T) from this run" in text


def test_eta_follows_the_variance_law():
    run = runner.start_run(toy(), toy_scene(steps=None, until_steady=True, rtol=0.01, max_time=1000.0))
    run.status = {"rel_err": 0.02, "blocking_rel": 0.02, "std_rel": 0.0, "window": 10.0, "window_from": 5.0,
                  "waiting": "relative standard error <= rtol 0.01"}
    left, basis = run.eta()
    assert left == pytest.approx(30.0) and basis == "A/sqrt(T) from this run"   # 2x the error: 4x the window
    fixed = runner.start_run(toy(), toy_scene(steps=100))
    fixed.sim.run(40)
    assert fixed.eta() == (pytest.approx(60 * fixed.sim.dt), "fixed length")


def test_progress_off_a_terminal_is_a_line_per_ten_seconds(monkeypatch):
    import time as time_mod

    class Stub:
        done = False

        def progress_text(self):
            return "line"

    clock = iter([0.0, 5.0, 9.9, 10.5, 15.0, 21.0, 22.0])
    monkeypatch.setattr(time_mod, "monotonic", lambda: next(clock))
    stream = io.StringIO()
    show = cli.common._progress_printer(stream, every=10.0, tty=False)
    for _ in range(6):
        show(Stub())
    assert len(_lines(stream)) == 3                  # at 0, 10.5 and 21
    stub = Stub()
    stub.done = True
    show(stub)
    assert len(_lines(stream)) == 4                  # and always the last one


def test_a_broken_progress_stream_does_not_stop_the_run():
    class Broken(io.StringIO):
        def write(self, s):
            raise BrokenPipeError

    show = cli.common._progress_printer(Broken(), every=0.0, tty=False)
    res = runner.run_method(toy(), toy_scene(steps=60), progress=show)
    assert res.steps == 60


# --------------------------------------------------------------------------- 7. result.json, umask
def test_result_json_says_which_rule_the_run_followed(tmp_path):
    r = runner.run_method(toy(), toy_scene(steps=None, rtol=0.5, max_time=40.0), out=tmp_path / "a")
    d = json.loads((tmp_path / "a" / "result.json").read_text())
    assert d["stopping_rule"] == "until_steady" and d["stopped_because"].startswith("steady state")
    assert d["scene"]["until_steady"] is False          # the scene as given: neither steps nor time
    # ... and what was in force, resolved: the rtol, the cap in time and steps, the transient bound
    rule = d["stopping"]
    assert rule["rule"] == "until_steady" and rule["rtol"] == 0.5 and rule["transient"] == "assumed"
    assert rule["max_time"] == pytest.approx(40.0, rel=0.01) and rule["max_steps"] * d["dt"] == rule["max_time"]
    assert 0 < rule["min_time"] <= rule["max_time"] and rule["check_every"] >= 1
    fixed = runner.run_method(toy(), toy_scene(steps=20))
    assert fixed.stopping_rule == "steps" and fixed.stopping == {"rule": "steps", "max_steps": 20,
                                                                 "max_time": pytest.approx(20 * fixed.dt)}
    timed = runner.run_method(toy(), toy_scene(steps=None, time=0.5))
    assert timed.stopping_rule == "time" and timed.stopping["max_time"] == pytest.approx(0.5, rel=0.2)
    assert refsim.run(method="analytic").stopping == {"rule": "closed form"}
    assert r.stopping_rule == "until_steady"


@pytest.mark.parametrize("mask", [0o022, 0o027, 0o077])
def test_files_honour_the_umask(tmp_path, mask):
    from refsim.storage import atomic_write_bytes, current_umask
    old = os.umask(mask)
    try:
        assert current_umask() == mask
        atomic_write_bytes(tmp_path / "f.bin", b"x")
        assert (tmp_path / "f.bin").stat().st_mode & 0o777 == 0o666 & ~mask
        if mask == 0o022:
            out = tmp_path / "run"
            assert cli.main(["run", "--method", "analytic", "--quiet", "--out", str(out)]) == 0
            for name in ("result.json", "arrays.npz", "run.png"):
                assert (out / name).stat().st_mode & 0o777 == 0o644, name
    finally:
        os.umask(old)


# --------------------------------------------------------------------------- 8. pipes and warnings
def _closed_stdout(*args, timeout=300, cwd=None):
    p = subprocess.Popen([sys.executable, "-m", "refsim.cli", *args], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, cwd=cwd, env=dict(os.environ, MPLBACKEND="Agg"))
    p.stdout.close()                     # the reader goes away before refsim writes a line (`| head -0`)
    err = p.stderr.read().decode()
    return p.wait(timeout=timeout), err


def test_run_into_a_closed_pipe_finishes_without_a_traceback(tmp_path):
    rc, err = _closed_stdout("run", "--method", "pd", "--particles", "400", "--steps", "100", "--quiet",
                             "--out", str(tmp_path / "o"))
    assert "Traceback" not in err and "BrokenPipeError" not in err, err
    assert rc == 0 and (tmp_path / "o" / "result.json").exists() and (tmp_path / "o" / "run.png").exists()
    rc, err = _closed_stdout("methods")
    assert rc == 141 and "Traceback" not in err and "BrokenPipe" not in err, err


def test_the_deliberate_divergence_test_raises_no_warnings():
    spec = importlib.util.spec_from_file_location("hard_cases", ROOT / "tests" / "test_hard_cases.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        mod.test_divergence_from_an_absurd_time_step_is_caught()


# --------------------------------------------------------------------------- 9. the divergence message
def test_divergence_message_prints_plain_integers_and_at_most_five():
    e = DivergenceError(12, "particle passed through a wall", np.arange(244, 260, dtype=np.int64), "dt too large")
    assert "(particles [244, 245, 246, 247, 248])" in str(e) and "np.int64" not in str(e)
    assert all(type(p) is int for p in e.particles)


# --------------------------------------------------------------------------- 11. docs and tutorials agree
def _readme_main_job():
    text = (ROOT / "README.md").read_text()
    m = re.search(r"refsim run (--method sph --concentration 0\.15 [^\n`]*)", text)
    assert m, "the README's main job"
    return m.group(1).strip()


def test_the_user_guide_quotes_the_readme_main_job():
    assert f"refsim run {_readme_main_job()}" in (ROOT / "docs" / "user-guide.md").read_text()


def test_tutorial_01_cli_equivalent_is_the_same_scene_as_its_script():
    text = (ROOT / "tutorials" / "01_first_channel_flow.py").read_text()
    cmd = re.search(r"`(refsim run [^`]+)`", text).group(1)
    a = cli.build_parser().parse_args(shlex.split(cmd)[1:])
    script = re.search(r"scene = dict\((method=\"sph\"[^)]*until_steady=True[^)]*)\)", text).group(1)
    fields = eval(f"dict({script})")                 # noqa: S307 - the tutorial's own literal
    assert a.rtol == fields.get("rtol") and a.init == fields["init"] == "rest"
    for k in ("method", "concentration", "n_particles", "seed"):
        assert getattr(a, k) == fields[k], k


def test_tutorial_02_cli_equivalent_is_the_small_sweep_of_its_script():
    text = (ROOT / "tutorials" / "02_viscosity_vs_concentration.py").read_text()
    cmd = re.search(r"`(refsim sweep [^`]+)`", text).group(1)
    a = cli.build_parser().parse_args(shlex.split(cmd)[1:])
    m = re.search(r"else:\n\s+CONCENTRATIONS, SEEDS, N, RUN = (.+)\n", text)
    conc, seeds, n, run = eval(m.group(1))     # noqa: S307 - the script's own literal
    assert [float(c) for c in a.concentrations.split(",")] == conc
    assert int(a.seeds) == seeds and int(a.particles) == n and a.rtol == run["rtol"]


def test_run_announces_the_build_after_validation_and_before_progress(tmp_path, capsys):
    """The build (an equilibration: minutes at large N) is announced once the scene is valid, so a
    long silence is explained; bad input still gets its one line and nothing else."""
    assert cli.main(["run", "--method", "sph", "--particles", "400", "--concentration", "0.9",
                 "--out", str(tmp_path / "bad")]) == 2
    assert "building" not in capsys.readouterr().err
    assert cli.main(["run", "--method", "sph", "--particles", "400", "--steps", "20", "--no-plot",
                 "--out", str(tmp_path / "ok")]) == 0
    err = capsys.readouterr().err.splitlines()
    assert err[0].startswith("building the scene (sph, N = 400, c = 0, seed 0)")
    assert len(err) >= 2 and "step" in err[-1]
    assert cli.main(["run", "--method", "sph", "--particles", "400", "--steps", "20", "--no-plot", "--quiet",
                 "--overwrite", "--out", str(tmp_path / "ok")]) == 0
    assert capsys.readouterr().err == ""
