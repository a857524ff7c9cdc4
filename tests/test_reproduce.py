"""`refsim reproduce`: figures from (monkeypatched, tiny) presets, CSV equal to the closed forms."""
from __future__ import annotations

import csv

import pytest

from refsim import registry, reproduce, theory
from refsim.cli import main

from test_sweep import NOISY

PNG = b"\x89PNG\r\n\x1a\n"
TINY = {"methods": ["analytic"], "particles": 900, "seeds": 2, "concentrations": [0.0, 0.1, 0.2, 0.3],
        "fig4_concentrations": [0.1, 0.3], "fig5_concentrations": [0.0, 0.3], "fig7_particles": 1800,
        "fig7_seeds": 1, "snapshot_concentrations": [0.15], "snapshot_steps": {"pd": 5, "sph": 0}}


def read_csv(path):
    with open(path) as fh:
        return list(csv.DictReader(fh))


@pytest.fixture
def tiny(monkeypatch):
    monkeypatch.setitem(reproduce.PRESETS, "quick", dict(TINY))
    return reproduce.PRESETS["quick"]


def test_fig6_quick_with_the_analytic_method(tmp_path, tiny, capsys):
    assert main(["reproduce", "fig6", "--quick", "--workers", "2", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "fig6.png").read_bytes()[:8] == PNG
    rows = read_csv(tmp_path / "fig6.csv")
    assert [float(r["concentration"]) for r in rows] == TINY["concentrations"]
    for r in rows:
        c = float(r["concentration"])
        assert abs(float(r["mu_rel"]) - theory.fit34(c)) < 1e-12
        assert float(r["einstein"]) == theory.einstein(c) and int(r["runs"]) == 2
    out = capsys.readouterr().out
    assert "mean +- std over 2 seeds" in out
    table = [line.split() for line in out.splitlines() if line.startswith("analytic ")]
    assert [float(t[1]) for t in table] == TINY["concentrations"]
    assert all(abs(float(t[3]) - theory.fit34(float(t[1]))) < 1e-4 and t[5] == "2" for t in table)
    assert "k = 28.5" in out
    # a second figure from the same sweep runs nothing again
    assert main(["reproduce", "fig5", "--out", str(tmp_path)]) == 0
    assert "8 runs, 8 already done, 0 to run" in capsys.readouterr().err
    assert (tmp_path / "fig5.png").read_bytes()[:8] == PNG


def test_fig4_fig5_fig7_with_a_noisy_method(tmp_path, tiny, capsys):
    tiny["methods"] = ["noisy", "analytic"]
    registry.register(NOISY, name="test-noisy")
    try:
        for fig in ("fig4", "fig5", "fig7"):
            assert main(["reproduce", fig, "--workers", "2", "--out", str(tmp_path)]) == 0
            assert (tmp_path / f"{fig}.png").read_bytes()[:8] == PNG
    finally:
        registry.unregister(NOISY)
    err = capsys.readouterr().err
    assert err.count("16 runs, 16 already done, 0 to run") == 2      # fig5 and fig7 reuse fig4's sweep
    f4 = read_csv(tmp_path / "fig4.csv")
    assert {(r["method"], r["concentration"]) for r in f4} == {("noisy", "0.1"), ("noisy", "0.3")}
    assert all(r["seed"] == "0" for r in f4)
    f5 = read_csv(tmp_path / "fig5.csv")
    assert {r["method"] for r in f5} == {"noisy", "analytic"}
    assert all(r["runs"] == "2" for r in f5)
    f7 = read_csv(tmp_path / "fig7.csv")
    assert sorted({r["n_particles"] for r in f7}) == ["1800", "900"]
    assert all(r["runs"] == ("2" if r["n_particles"] == "900" else "1") for r in f7)
    assert all(abs(float(r["mu_rel"]) - theory.fit34(float(r["concentration"]))) < 1e-12
               for r in f7 if r["method"] == "analytic")


def test_failed_runs_still_give_a_figure_and_exit_3(tmp_path, tiny, capsys):
    tiny.update(methods=["noisy"], concentrations=[0.0, 0.1, 0.25])   # noisy diverges at c = 0.25
    registry.register(NOISY, name="test-noisy")
    try:
        assert main(["reproduce", "fig6", "--workers", "2", "--out", str(tmp_path)]) == 3
    finally:
        registry.unregister(NOISY)
    assert "2 of 6 runs failed" in capsys.readouterr().err
    assert (tmp_path / "fig6.png").read_bytes()[:8] == PNG
    assert [r["runs"] for r in read_csv(tmp_path / "fig6.csv")] == ["2", "2", "0"]


def test_snapshots_need_a_particle_method(tmp_path, tiny, capsys):
    assert main(["reproduce", "snapshots", "--out", str(tmp_path)]) == 2
    assert "particle method" in capsys.readouterr().err
    assert not (tmp_path / "snapshots.png").exists()


def test_snapshots_with_pd(tmp_path, tiny):
    tiny["methods"] = ["pd"]
    tiny["particles"] = 1600
    try:
        code = main(["reproduce", "snapshots", "--out", str(tmp_path)])
    except (NotImplementedError, ImportError):
        pytest.skip("pd cannot build yet")
    assert code == 0 and (tmp_path / "snapshots.png").read_bytes()[:8] == PNG
    rows = read_csv(tmp_path / "snapshots.csv")
    kinds = {r["kind"] for r in rows}
    assert kinds == {"0", "1", "2"} and {r["steps"] for r in rows} == {"5"}


def test_presets_are_complete():
    keys = set(reproduce.PRESETS["quick"])
    assert set(reproduce.PRESETS["full"]) == keys
    assert reproduce.PRESETS["full"]["particles"] == 40000 and reproduce.PRESETS["full"]["fig7_particles"] == 80000
    for name in ("quick", "full"):
        p = reproduce.PRESETS[name]
        assert 0.0 in p["concentrations"] and p["seeds"] == 5
        assert set(p["fig4_concentrations"]) <= set(p["concentrations"])
        assert set(p["fig5_concentrations"]) <= set(p["concentrations"])
    res = reproduce.PRESETS["resolution"]      # R/a = 0.05 sqrt(N): 2, 3, 4, 5, 7, 10
    assert [0.05 * n ** 0.5 for n in res["resolution_particles"]["sph"]] == pytest.approx([2, 3, 4, 5, 7, 10])
    assert 0.0 in res["concentrations"] and res["seeds"] >= 3


def test_bad_figure_and_preset_exit_2(tmp_path, capsys):
    assert main(["reproduce", "fig9", "--out", str(tmp_path / "x")]) == 2
    assert main(["reproduce", "fig6", "--quick", "--full", "--out", str(tmp_path / "x")]) == 2
    assert main(["reproduce", "fig6", "--workers", "-1", "--out", str(tmp_path / "x")]) == 2
    assert capsys.readouterr().err.count("error") == 3
    assert not (tmp_path / "x").exists()
