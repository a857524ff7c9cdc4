"""``refsim bench``: the machine it ran on, and the same-run comparison with a reference step
(``--reference DIR``, :mod:`refsim.against_reference`).  No test asserts a time."""
import json
import statistics
import textwrap

from refsim import against_reference, machine
from refsim.cli import main


def test_machine_names_the_cpu_and_the_versions():
    info = machine.machine_info()
    assert info["cpu_model"] and info["cores"] >= 1 and info["numpy"] and info["scipy"]
    assert info["cpu_model"] in machine.describe()


def test_reference_folder_must_hold_the_reference_step(tmp_path, capsys):
    assert main(["bench", "--reference", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "bench.py and mkcfg.py" in err


def test_against_reference_alternates_and_reports_the_ratio(tmp_path, capsys):
    """A fake reference at a known speed: each round runs it and refsim's step in fresh processes,
    and the table reports refsim's median over the reference's (the ratio is what gets read)."""
    ref = tmp_path / "ref"
    ref.mkdir()
    (ref / "mkcfg.py").write_text("")
    (ref / "bench.py").write_text(textwrap.dedent('''
        import json
        print(json.dumps({"psps": 1.0e6, "t_step_ms": 1.0, "n": 2500, "maxrss_MB": 10.0}))
    '''))
    out = tmp_path / "runs.json"
    from refsim import kernels
    kerns = ["numpy"] + (["compiled"] if kernels.numba_module() is not None else [])
    assert against_reference.main([str(ref), "--rounds", "2", "--particles", "2500", "--methods", "pd",
                                   "--steps", "2", "--reps", "1", "--json", str(out),
                                   "--kernels", ",".join(kerns)]) == 0
    text = capsys.readouterr().out
    assert "machine:" in text and "reference pd" in text
    runs = json.loads(out.read_text())["runs"]
    assert len(runs["reference|pd|0|"]) == 2
    for k in kerns:
        assert f"refsim pd {k} (block 32768)" in text
        got = runs[f"refsim|pd|32768|{k}"]
        assert len(got) == 2 and all(r["kernel"] == k for r in got)
    ours = [r["psps"] for r in runs["refsim|pd|32768|numpy"]]
    line = next(ln for ln in text.splitlines() if ln.startswith("refsim pd numpy (block 32768)"))
    ratio = float(line.split()[-4])              # ratio of medians (then median ratio, RSS, compile s)
    assert abs(ratio - statistics.median(ours) / 1e6) < 0.006          # printed to 2 decimals
