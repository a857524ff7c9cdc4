"""A refactoring changes no number: a short PD and SPH run with proppant, against the results the code
of commit 4e52c6d recorded (tests/data/reference_runs.json, written by
``python tests/data/record_reference_runs.py tests/data/reference_runs.json``).

The series (centre-of-mass velocity, the disks' positions and spread) are compared by SHA-256 of their
bytes, the scalars exactly: a restructuring that keeps every floating-point operation in its order
keeps every bit.  A change that reorders sums on purpose (a faster kernel) re-records the file and
says so in its commit: the SPH sums as sparse incidence products (issue 18) did, and moved the SPH
run's parabola deviation, v_max and layer mean in the 15th-16th digit (v_av and mu_eff kept every bit; the
series by at most a few 1e-16 relative); the refactoring of issue 16 kept every bit before that.
"""
import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

import refsim

RECORDED = json.loads((Path(__file__).parent / "data" / "reference_runs.json").read_text())


@pytest.mark.parametrize("name", sorted(RECORDED))
def test_a_run_with_proppant_gives_the_recorded_numbers_to_the_bit(name):
    case = RECORDED[name]
    res = refsim.run(**case["scene"])
    want = case["result"]
    got = res.to_dict()
    for key in ("v_av", "mu_eff", "parabola_deviation", "v_max", "v_av_layers", "dt", "n_total", "n_proppant",
                "concentration", "time", "steps"):
        assert got[key] == want[key], (key, got[key], want[key])
    for key, digest in want["series_sha256"].items():
        arr = np.ascontiguousarray(np.asarray(res.series[key]), dtype=float)
        assert hashlib.sha256(arr.tobytes()).hexdigest() == digest, key
