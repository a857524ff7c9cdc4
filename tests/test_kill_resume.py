"""A run killed with SIGKILL at a random step and resumed ends with a result identical to the
uninterrupted run (same seed and build)."""
import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

CMD = ["-m", "refsim.cli", "run", "--method", "pd", "--particles", "400", "--concentration", "0",
       "--seed", "7", "--steps", "3000", "--checkpoint-every", "150", "--quiet"]


def refsim_cli(args, **kw):
    return subprocess.run([sys.executable, *args], capture_output=True, text=True, timeout=300, **kw)


def load(d):
    r = json.loads((Path(d) / "result.json").read_text())
    with np.load(Path(d) / "arrays.npz") as z:
        series = {k: z[k] for k in z.files}
    return r, series


@pytest.mark.slow
def test_sigkill_then_resume_is_bit_identical(tmp_path):
    ref = tmp_path / "ref"
    assert refsim_cli(CMD + ["--out", str(ref)]).returncode == 0
    r0, s0 = load(ref)
    rng = random.Random(12345)
    for trial in range(3):
        out = tmp_path / f"killed{trial}"
        p = subprocess.Popen([sys.executable, *CMD, "--out", str(out)], stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL)
        # wait for the first checkpoint, then kill at a random later moment
        t0 = time.time()
        while not (out / "checkpoint.npz").exists() and p.poll() is None and time.time() - t0 < 120:
            time.sleep(0.02)
        time.sleep(rng.uniform(0.0, 1.0))
        if p.poll() is None:
            os.kill(p.pid, signal.SIGKILL)
        p.wait()
        if not (out / "result.json").exists():
            assert (out / "checkpoint.npz").exists()
            res = refsim_cli(["-m", "refsim.cli", "run", "--resume", str(out), "--quiet"])
            assert res.returncode == 0, res.stderr
        r1, s1 = load(out)
        for k in ("v_av", "v_av_stderr", "mu_eff", "mu_eff_stderr", "profile", "steps", "time",
                  "parabola_deviation", "steady_from_time"):
            assert r1[k] == r0[k], k
        for k in s0:
            np.testing.assert_array_equal(s1[k], s0[k])
        assert not (out / "checkpoint.npz").exists()
        assert not [f for f in os.listdir(out) if f.endswith(".tmp")]
