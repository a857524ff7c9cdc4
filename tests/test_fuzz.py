"""Bad scene files and CLI arguments: one clear message naming the field, exit code 2, nothing on disk."""
import json
import math
import os

import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from refsim import cli

GOOD = {"method": "analytic", "concentration": 0.1, "n_particles": 900, "seed": 1, "steps": 10}

BAD_VALUES = {
    "method": [st.sampled_from(["lbm", "", "PD"]), st.integers(), st.floats(allow_nan=True)],
    "concentration": [st.floats(0.5000001, 1e12), st.floats(-1e12, -1e-9), st.just(math.nan), st.just(math.inf),
                      st.text(st.characters(max_codepoint=0xFFFF, blacklist_categories=("Cs",)), max_size=5), st.booleans()],
    "n_particles": [st.integers(-10**6, 63), st.integers(4_000_001, 10**12), st.floats(64.5, 1e4).filter(
        lambda x: not float(x).is_integer()), st.text(st.characters(max_codepoint=0xFFFF, blacklist_categories=("Cs",)), max_size=3)],
    "seed": [st.integers(-10**9, -1), st.text(st.characters(max_codepoint=0xFFFF, blacklist_categories=("Cs",)), min_size=1, max_size=3), st.floats(0.1, 0.9)],
    "steps": [st.integers(-10**6, 0), st.just(math.nan), st.text(st.characters(max_codepoint=0xFFFF, blacklist_categories=("Cs",)), min_size=1, max_size=4)],
    "time": [st.floats(-1e9, 0.0), st.just(math.inf), st.just(-math.inf)],
    "rtol": [st.floats(0.5000001, 1e6), st.floats(-1.0, 0.0)],
    "init": [st.text(st.characters(max_codepoint=0xFFFF, blacklist_categories=("Cs",)), max_size=8).filter(lambda s: s not in ("poiseuille", "rest", "suspension"))],
    "dt": [st.floats(-1e3, 0.0), st.just(math.nan), st.floats(100.01, 1e9)],
    "radius_ratio": [st.floats(0.2500001, 10.0), st.floats(-1.0, 0.0)],
    "density_ratio": [st.floats(-10.0, 0.0), st.floats(100.1, 1e9)],
    "n_layers": [st.integers(-5, 1), st.integers(1001, 10**7)],
    "body_force": [st.floats(-1.0, -1e-12), st.floats(1.0001, 1e9)],
    "proppant": [st.just([[1.0]]), st.just("here"), st.just([[math.nan, 2.0]])],
}


def toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    raise TypeError(v)


@st.composite
def bad_scenes(draw):
    field = draw(st.sampled_from(sorted(BAD_VALUES)))
    value = draw(st.one_of(*BAD_VALUES[field]))
    scene = dict(GOOD)
    scene[field] = value
    return field, scene


def _check_failed(capsys, out, rc, field, flag=None):
    err = capsys.readouterr().err
    assert rc == 2, err
    assert err.count("\n") == 1 and err.startswith("refsim"), err
    assert field in err or (flag and f"--{flag}" in err), (field, err)
    assert not os.path.exists(out)


@pytest.mark.property
@settings(max_examples=150, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(bad_scenes())
def test_bad_scene_files(tmp_path_factory, capsys, case):
    field, scene = case
    d = tmp_path_factory.mktemp("fuzz")
    path = d / "scene.toml"
    path.write_text("".join(f"{k} = {toml_value(v)}\n" for k, v in scene.items()))
    out = d / "out"
    rc = cli.main(["run", str(path), "--out", str(out), "--quiet"])
    _check_failed(capsys, out, rc, field)


@pytest.mark.property
@settings(max_examples=60, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.sampled_from(["concentration", "particles", "seed", "steps", "time", "dt", "rtol", "body-force"]),
       st.sampled_from(["-1", "nan", "1e99", "-inf", "0"]))
def test_bad_cli_arguments(tmp_path_factory, capsys, flag, value):
    field = {"particles": "n_particles", "body-force": "body_force"}.get(flag, flag)
    if value == "0" and field in ("concentration", "seed", "body_force"):
        value = "-2"
    d = tmp_path_factory.mktemp("fuzzcli")
    out = d / "out"
    rc = cli.main(["run", "--method", "analytic", f"--{flag}", value, "--out", str(out), "--quiet"])
    _check_failed(capsys, out, rc, field, flag)


@pytest.mark.property
@settings(suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.binary(max_size=200) | st.text(max_size=200))
def test_malformed_toml(tmp_path_factory, capsys, junk):
    d = tmp_path_factory.mktemp("junk")
    path = d / "scene.toml"
    path.write_bytes(junk if isinstance(junk, bytes) else junk.encode())
    out = d / "out"
    rc = cli.main(["run", str(path), "--out", str(out), "--quiet", "--method", "analytic"])
    err = capsys.readouterr().err
    if rc == 0:   # junk that happens to be a valid empty scene: nothing else to check
        return
    assert rc == 2 and err.startswith("refsim: error:") and err.count("\n") == 1, err
    assert not os.path.exists(out)


def test_unknown_key(tmp_path, capsys):
    p = tmp_path / "s.toml"
    p.write_text('method = "analytic"\nconcentratoin = 0.1\n')
    rc = cli.main(["run", str(p), "--out", str(tmp_path / "o"), "--quiet"])
    _check_failed(capsys, tmp_path / "o", rc, "concentratoin")


def test_output_folders_never_mixed(tmp_path, capsys):
    out = tmp_path / "o"
    assert cli.main(["run", "--method", "analytic", "--concentration", "0.1", "--out", str(out), "--quiet"]) == 0
    # same scene again: allowed (same run)
    assert cli.main(["run", "--method", "analytic", "--concentration", "0.1", "--out", str(out), "--quiet"]) == 0
    rc = cli.main(["run", "--method", "analytic", "--concentration", "0.2", "--out", str(out), "--quiet"])
    assert rc == 2 and "out" in capsys.readouterr().err
    assert cli.main(["run", "--method", "analytic", "--concentration", "0.2", "--out", str(out),
                     "--quiet", "--overwrite"]) == 0


def _valid_sweep_json():
    from refsim.sweep import define_sweep
    return {"plan": define_sweep("analytic", [0.0, 0.1], 2), "runs": 4, "refsim_version": "x"}


MALFORMED_SWEEPS = {
    "a list": [],
    "plan a list": {"plan": []},
    "plan a string": {"plan": "pd"},
    "no seeds": {"plan": {k: v for k, v in _valid_sweep_json()["plan"].items() if k != "seeds"}},
    "no fields": {"plan": {k: v for k, v in _valid_sweep_json()["plan"].items() if k != "fields"}},
    "seeds a string": {"plan": {**_valid_sweep_json()["plan"], "seeds": "abc"}},
    "seeds of strings": {"plan": {**_valid_sweep_json()["plan"], "seeds": ["a"]}},
    "methods a number": {"plan": {**_valid_sweep_json()["plan"], "methods": 3}},
    "unknown method": {"plan": {**_valid_sweep_json()["plan"], "methods": ["lbm"]}},
    "nested concentrations": {"plan": {**_valid_sweep_json()["plan"], "concentrations": [[0.0]]}},
    "fields a list": {"plan": {**_valid_sweep_json()["plan"], "fields": [1]}},
    "a field named like a list": {"plan": {**_valid_sweep_json()["plan"], "fields": {"seeds": 2}}},
    "bad field value": {"plan": {**_valid_sweep_json()["plan"], "fields": {"rtol": "x"}}},
    "fractional particles": {"plan": {**_valid_sweep_json()["plan"], "particles": [900.5]}},
    "body forces of text": {"plan": {**_valid_sweep_json()["plan"], "body_forces": ["g"]}},
}


@pytest.mark.parametrize("name", sorted(MALFORMED_SWEEPS))
def test_fit_on_a_malformed_sweep_json_is_one_line(tmp_path, capsys, name):
    """`refsim fit` on a sweep.json of the wrong shape, missing keys or wrong types: exit 2, one line
    naming the file (they were tracebacks: TypeError, KeyError, AttributeError)."""
    (tmp_path / "sweep.json").write_text(json.dumps(MALFORMED_SWEEPS[name]))
    assert cli.main(["fit", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("refsim: error: sweep folder") and "sweep.json" in err, err


@pytest.mark.property
@settings(max_examples=60, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.sampled_from(["methods", "concentrations", "seeds", "particles", "body_forces", "fields"]),
       st.recursive(st.none() | st.booleans() | st.floats() | st.integers() | st.text(max_size=4),
                    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=4), inner, max_size=3),
                    max_leaves=6))
def test_fit_never_tracebacks_on_a_mutated_sweep_json(tmp_path_factory, capsys, key, value):
    d = tmp_path_factory.mktemp("sweepjson")
    doc = _valid_sweep_json()
    doc["plan"][key] = value
    (d / "sweep.json").write_text(json.dumps(doc))
    rc = cli.main(["fit", str(d)])
    err = capsys.readouterr().err
    assert rc in (0, 2), err
    assert rc == 0 or err.count("\n") == 1, err
