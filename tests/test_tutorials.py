"""The tutorials run as scripts, small (REFSIM_TUTORIAL_SIZE=tiny), and write their figures.

Each runs in a fresh process with its output (and the SPH equilibration cache) in a temporary
folder, so nothing is written to the working tree.  ``REFSIM_TUTORIAL_METHOD`` set in the
environment is passed on (tutorial 2 uses ``sph`` by default).
"""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

TUTORIALS = Path(__file__).resolve().parents[1] / "tutorials"
PNG = b"\x89PNG\r\n\x1a\n"

CASES = [
    pytest.param("01_first_channel_flow.py", ["01_profile.png", "01_com_velocity.png"],
                 id="01_first_channel_flow"),
    pytest.param("02_viscosity_vs_concentration.py", ["02_relative_viscosity.png"],
                 marks=pytest.mark.slow, id="02_viscosity_vs_concentration"),
    pytest.param("03_writing_a_plugin.py", ["03_dpd_profile.png"], id="03_writing_a_plugin"),
    pytest.param("04_pd_fluid_and_calibration.py", ["04_pd_fluid.png"], marks=pytest.mark.slow,
                 id="04_pd_fluid_and_calibration"),
    pytest.param("05_sph_fluid.py", ["05_sph_fluid.png"], marks=pytest.mark.slow, id="05_sph_fluid"),
    pytest.param("06_proppant_model.py", ["06_proppant.png"], marks=pytest.mark.slow, id="06_proppant_model"),
    pytest.param("07_poiseuille_and_profile_fit.py", ["07_poiseuille.png"], marks=pytest.mark.slow,
                 id="07_poiseuille_and_profile_fit"),
    pytest.param("08_resolution_study.py", ["08_resolution.png"], marks=pytest.mark.slow, id="08_resolution_study"),
    pytest.param("09_power_law_carrier.py", ["09_power_law.png"], marks=pytest.mark.slow, id="09_power_law_carrier"),
]


def test_every_tutorial_is_tested():
    listed = {c.values[0] for c in CASES}
    assert listed == {p.name for p in TUTORIALS.glob("[0-9][0-9]_*.py")}


@pytest.mark.parametrize("script,figures", CASES)
def test_tutorial_runs_and_writes_its_figures(script, figures, tmp_path):
    out = tmp_path / "out"
    env = dict(os.environ, REFSIM_TUTORIAL_SIZE="tiny", REFSIM_TUTORIAL_OUT=str(out), MPLBACKEND="Agg",
               REFSIM_CACHE=str(tmp_path / "cache"))
    p = subprocess.run([sys.executable, str(TUTORIALS / script)], cwd=tmp_path, env=env,
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, f"{script} failed:\n{p.stdout[-3000:]}\n{p.stderr[-5000:]}"
    for name in figures:
        fig = out / name
        assert fig.exists(), f"{script} did not write {name}"
        data = fig.read_bytes()
        assert data.startswith(PNG) and len(data) > 5000, f"{name} is not a plausible PNG"


def test_tutorials_are_jupytext_percent_scripts():
    """Each opens as a notebook: a jupytext header and `# %%` cells, markdown cells among them."""
    for path in sorted(TUTORIALS.glob("[0-9][0-9]_*.py")):
        text = path.read_text()
        assert text.startswith("# ---\n# jupyter:") and "format_name: percent" in text, path.name
        assert text.count("\n# %% [markdown]") >= 2 and text.count("\n# %%\n") >= 2, path.name
        assert "REFSIM_TUTORIAL_SIZE" in text and "REFSIM_TUTORIAL_OUT" in text, path.name
