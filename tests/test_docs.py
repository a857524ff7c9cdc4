"""docs/plugins.md is executed, block by block, so that it cannot drift from the code (issue 17).

Every fenced code block of the guide is preceded by a marker comment saying what it is:

``<!-- doc-test: file PATH -->``      a file of the example plugin ``refsim-wca``, written to a temporary
                                      folder; the plugin is imported from there, its own tests and the
                                      kit run on it (and, marked slow, it is pip-installed);
``<!-- doc-test: layout -->``         the plugin's file tree: exactly the files of the ``file`` blocks;
``<!-- doc-test: python -->``         code for a session, executed with the plugin importable;
``<!-- doc-test: shell -->``          commands, run from the folder holding the plugin (slow);
``<!-- doc-test: output CMD -->``     lines the command prints (slow: compared with the real output);
``<!-- doc-test: signature CLS -->``  an interface listing: its methods have the parameters of CLS's;
``<!-- doc-test: excerpt PATH -->``   an excerpt of a repository file: every line but ``...`` is in it.

A block without a marker fails the test, so a new block is a tested block.
"""
from __future__ import annotations

import importlib
import importlib.util
import inspect
import json
import os
import re
import shlex
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from refsim import registry, testing

ROOT = Path(__file__).resolve().parents[1]
GUIDE = ROOT / "docs" / "plugins.md"
PLUGIN = "refsim-wca"
MARKER = re.compile(r"<!--\s*doc-test:\s*(\w+)\s*(.*?)\s*-->")


def blocks(path=GUIDE):
    """``[(kind, argument, language, text, line)]`` for every fenced block of ``path``."""
    lines = path.read_text().splitlines()
    out, k = [], 0
    while k < len(lines):
        m = re.match(r"^```(\w*)\s*$", lines[k])
        if not m:
            k += 1
            continue
        start, lang = k, m.group(1)
        end = next(j for j in range(k + 1, len(lines)) if lines[j].startswith("```"))
        prev = next((lines[j] for j in range(start - 1, -1, -1) if lines[j].strip()), "")
        mk = MARKER.search(prev)
        out.append((mk.group(1) if mk else None, mk.group(2) if mk else "", lang,
                    "\n".join(lines[start + 1:end]) + "\n", start + 1))
        k = end + 1
    return out


def of_kind(kind):
    return [b for b in blocks() if b[0] == kind]


def write_plugin(folder: Path) -> Path:
    for _, rel, _, text, _ in of_kind("file"):
        p = folder / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
    return folder / PLUGIN


def test_every_block_is_marked_and_every_marker_known():
    known = {"file", "layout", "python", "shell", "output", "signature", "excerpt"}
    bs = blocks()
    assert len(bs) >= 10
    unmarked = [line for kind, _, _, _, line in bs if kind is None]
    assert not unmarked, f"code blocks of docs/plugins.md without a doc-test marker at lines {unmarked}"
    assert {kind for kind, *_ in bs} <= known


def test_layout_lists_exactly_the_files_of_the_guide():
    (layout,) = of_kind("layout")
    lines = layout[3].splitlines()
    assert lines[0].strip() == f"{PLUGIN}/"
    listed = {f"{PLUGIN}/{line.split()[0]}" for line in lines[1:] if line.strip()}
    assert listed == {rel for _, rel, *_ in of_kind("file")}


@pytest.mark.filterwarnings("ignore:Support for `\\[tool.setuptools\\]`")
def test_pyproject_is_installable_as_written(tmp_path):
    """The guide's pyproject.toml has what pip needs (issue 17: no version, no build-system) and the
    entry point of the package it describes; setuptools' own validation accepts it."""
    root = write_plugin(tmp_path)
    data = tomllib.loads((root / "pyproject.toml").read_text())
    assert data["build-system"]["build-backend"] and data["build-system"]["requires"]
    assert data["project"]["name"] == PLUGIN and data["project"]["version"]
    assert data["project"]["entry-points"]["refsim"] == {"wca": "refsim_wca"}
    from setuptools.config.pyprojecttoml import read_configuration
    read_configuration(root / "pyproject.toml")        # raises on an invalid [project] table


@pytest.fixture
def plugin_on_path(tmp_path):
    """The guide's plugin written out and importable from its folder, as in a session."""
    root = write_plugin(tmp_path)
    sys.path.insert(0, str(root))
    importlib.invalidate_caches()
    try:
        yield root
    finally:
        sys.path.remove(str(root))
        mod = sys.modules.get("refsim_wca")
        if mod is not None:
            registry.unregister(mod)
        for name in [n for n in sys.modules if n == "refsim_wca" or n.startswith("refsim_wca.")]:
            del sys.modules[name]


def test_the_plugin_of_the_guide_passes_the_kit_and_its_own_tests(plugin_on_path):
    import refsim_wca
    testing.check_force_model(refsim_wca.WCAForce.example())
    testing.check_method(refsim_wca.WCAMethod(), bad=[{"concentration": 0.1}])
    spec = importlib.util.spec_from_file_location("doc_test_wca", plugin_on_path / "tests" / "test_wca.py")
    tests = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tests)
    names = [n for n in vars(tests) if n.startswith("test_")]
    assert len(names) >= 3
    for n in names:
        getattr(tests, n)()


def test_python_blocks_run(plugin_on_path):
    bs = of_kind("python")
    assert bs
    for _, _, _, text, line in bs:
        try:
            exec(compile(text, f"docs/plugins.md:{line}", "exec"), {"__name__": "__doc_block__"})
        except Exception as exc:  # noqa: BLE001
            pytest.fail(f"the python block at docs/plugins.md:{line} failed: {type(exc).__name__}: {exc}")
    assert "wca" not in registry.methods()              # the session block unregisters what it registered


def test_the_guide_says_what_the_kit_says_about_a_short_range_force(plugin_on_path):
    """Without typical_spacing the WCA force fails as the guide describes, and the message names the
    check, the quantity, the tolerance and the fix."""
    import refsim_wca

    class Bare(refsim_wca.WCAForce):
        def __init__(self):
            super().__init__()
            del self.typical_spacing, self.typical_mass, self.typical_dt

    with pytest.raises(testing.KitFailure) as e:
        testing.check_momentum_conservation(Bare())
    msg = str(e.value)
    assert msg.startswith("check_momentum_conservation(wca) failed: |change of total momentum|")
    assert "allowed" in msg and "typical_spacing = cutoff / 2.5" in msg and "likely fix" in msg
    assert "|change of total momentum| after 100 steps = 6.43e+18" in GUIDE.read_text().replace("\n    ", " ")


@pytest.mark.parametrize("block", of_kind("signature"), ids=lambda b: b[1])
def test_interface_listings_match_the_code(block):
    _, target, _, text, line = block
    module, name = target.rsplit(".", 1)
    cls = getattr(importlib.import_module(module), name)
    found = re.findall(r"def (\w+)\((.*?)\)\s*(?:->.*)?:", text)
    assert found, f"no def in the listing at line {line}"
    for meth, params in found:
        real = inspect.signature(getattr(cls, meth))
        doc = [p.strip().split("=")[0].strip() for p in params.split(",") if p.strip()]
        want = []
        for p in real.parameters.values():
            if p.kind is p.KEYWORD_ONLY and "*" not in want:
                want.append("*")
            want.append(p.name)
        assert doc == want, f"{target}.{meth}: the guide lists ({', '.join(doc)}), the code has ({', '.join(want)})"


@pytest.mark.parametrize("block", of_kind("excerpt"), ids=lambda b: b[1])
def test_excerpts_are_in_their_files(block):
    _, rel, _, text, line = block
    have = {x.strip() for x in (ROOT / rel).read_text().splitlines()}
    missing = [x for x in text.splitlines() if x.strip() and not x.strip().startswith("...")
               and x.strip() not in have]
    assert not missing, f"lines of the excerpt at docs/plugins.md:{line} not in {rel}: {missing}"


def test_the_runner_contract_table_matches_the_code():
    """The RunInfo table of section 3 is the one the code generates (refsim.RunInfo.table()), and
    calls required exactly the fields without a default."""
    from dataclasses import MISSING, fields
    from refsim import RunInfo
    text = GUIDE.read_text()
    section = text[text.index("## 3."):text.index("## 4.")]
    table = section[section.index("<!-- runinfo-table"):section.index("<!-- /runinfo-table -->")]
    assert table.split("\n", 1)[1].strip() == RunInfo.table()
    rows = dict(re.findall(r"^\| `(\w+)` \| ([^|]+) \|", table, flags=re.M))
    assert set(rows) == {f.name for f in fields(RunInfo)}
    for f in fields(RunInfo):
        required = f.default is MISSING and f.default_factory is MISSING
        assert (rows[f.name].strip() == "yes") == required, f.name
    assert rows["relaxation_time"].startswith("recommended")


# ------------------------------------------------------------------ packaged: pip and the shell block
# the offline-build probe and the network-failure hints of the example plugin's install test
from test_example_plugin import NETWORK_HINTS, _can_build_offline  # noqa: E402


def _env(site):
    env = dict(os.environ, PIP_DISABLE_PIP_VERSION_CHECK="1", PIP_NO_INPUT="1")
    env["PYTHONPATH"] = os.pathsep.join([str(site)] + [p for p in [env.get("PYTHONPATH")] if p])
    return env


@pytest.mark.slow
def test_shell_block_installs_and_runs_the_plugin(tmp_path, tmp_cache):
    """The shell block of section 4, run from the folder holding the plugin; ``pip install -e`` goes to
    a ``--target`` folder seen only by these processes (the environment running the suite is left as
    it was), ``refsim`` is this interpreter's ``-m refsim.cli``."""
    write_plugin(tmp_path)
    site = tmp_path / "site"
    (shell,) = of_kind("shell")
    outputs = {}
    for cmd in [c for c in shell[3].splitlines() if c.strip()]:
        argv = shlex.split(cmd)
        pip = argv[:4] == ["python", "-m", "pip", "install"]
        if pip:
            argv = [sys.executable, "-m", "pip", "install", "--no-deps", "--quiet", "--target", str(site), argv[-1]]
            if _can_build_offline():
                argv.insert(4, "--no-build-isolation")
        elif argv[0] == "refsim":
            argv = [sys.executable, "-m", "refsim.cli", *argv[1:]]
        else:
            pytest.fail(f"unexpected command in the shell block: {cmd}")
        p = subprocess.run(argv, cwd=tmp_path, env=_env(site), capture_output=True, text=True, timeout=600)
        if pip and p.returncode != 0 and "--no-build-isolation" not in argv and \
                any(h in p.stdout + p.stderr for h in NETWORK_HINTS):
            pytest.skip("pip needs the network to fetch setuptools for an isolated build and has none "
                        "(install setuptools>=70.1 or the wheel package to build offline)")
        assert p.returncode == 0, f"{cmd} failed:\n{p.stdout}\n{p.stderr}"
        outputs[" ".join(shlex.split(cmd)[:2])] = p.stdout
    for _, command, _, text, _ in of_kind("output"):
        real = {" ".join(x.split()) for x in outputs[command].splitlines()}
        for expected in text.splitlines():
            assert " ".join(expected.split()) in real, f"{command} did not print {expected!r}:\n{outputs[command]}"
    res = json.loads((tmp_path / "out" / "wca" / "result.json").read_text())
    assert res["method"] == "wca" and res["steps"] == 200 and res["v_av"] > 0
    assert (tmp_path / "out" / "wca" / "run.png").read_bytes().startswith(b"\x89PNG")


def test_the_contract_error_quoted_in_the_guide_is_the_real_one(plugin_on_path, monkeypatch):
    import refsim_wca
    import refsim_wca.method as wca_method
    from refsim import RunInfo, runner

    def without_min_time(**fields):          # the guide's example: a build that leaves min_time out
        fields.pop("min_time")
        return RunInfo(**fields)
    monkeypatch.setattr(wca_method, "RunInfo", without_min_time)
    NoMinTime = refsim_wca.WCAMethod

    with pytest.raises(runner.MethodContractError) as e:
        runner.start_run(NoMinTime(), testing.method_scene(NoMinTime()))
    text = " ".join(GUIDE.read_text().split())
    assert f"refsim: error: {e.value}" in text
