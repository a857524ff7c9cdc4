"""Run folders and inputs a user can trust (issue 15): bad values refused before any work."""
import numpy as np
import pytest

import refsim
from refsim.cli import main


@pytest.mark.parametrize("k", ["0", "-1"])
def test_checkpoint_every_below_one_is_refused_before_any_work(tmp_path, capsys, k):
    out = tmp_path / "run"
    assert main(["run", "--method", "analytic", "--checkpoint-every", k, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "checkpoint_every" in err
    assert not out.exists()


@pytest.mark.parametrize("k", [0, -1, 2.5, True, "5"])
def test_checkpoint_every_must_be_a_whole_number_in_the_api(k):
    with pytest.raises(refsim.SceneError, match="checkpoint_every"):
        refsim.run(method="analytic", checkpoint_every=k)
    assert refsim.run(method="analytic", checkpoint_every=np.int64(3)).mu_eff > 0


@pytest.mark.parametrize("dt", ["1e-300", "1e-320"])
def test_steps_from_time_over_dt_are_capped(tmp_path, capsys, dt):
    """--dt 1e-300 --time 1 would start 1e300 steps, 1e-320 overflowed: exit 2, one line, no steps."""
    out = tmp_path / "run"
    assert main(["run", "--method", "pd", "--particles", "400", "--dt", dt, "--time", "1", "--out", str(out),
                 "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "time = 1.0" in err and "steps" in err
    assert not (out / "result.json").exists()
