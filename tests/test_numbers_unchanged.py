"""A refactoring changes no number: a short PD and SPH run with proppant, against the results recorded in
tests/data/reference_runs.json (written by ``python tests/data/record_reference_runs.py
tests/data/reference_runs.json``; last by the code of commit 60caf49, equal to the bit to that of 73c9c4f
on the same machine).

On a machine with the recording's NumPy SIMD targets (the file's ``machine``) the scalars are compared
exactly and the series (centre-of-mass velocity, the disks' positions and spread) by SHA-256 of their
bytes: a restructuring that keeps every floating-point operation in its order keeps every bit.  Elsewhere
they are compared to 1e-12 relative: NumPy picks its SIMD kernels at run time (reductions and
transcendental functions by the CPU's vector width), and SPH's last bits follow them (measured on one
machine with AVX-512 and with it disabled: 1.2e-15 in the series after 150 steps, 2.6e-16 in mu_eff; the
recording of an Intel Xeon with AVX512_SPR against this file's AMD EPYC: 6e-16 in the parabola deviation,
the series' digests differing), while PD keeps every bit on both.  A change that reorders sums on purpose
(a faster kernel) re-records the file and says so in its commit: the SPH sums as sparse incidence
products (issue 18) did, and moved the SPH run's parabola deviation, v_max and layer mean in the
15th-16th digit (v_av and mu_eff kept every bit; the series by at most a few 1e-16 relative); the
refactoring of issue 16 kept every bit before that.
"""
import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

import refsim

RECORDED = json.loads((Path(__file__).parent / "data" / "reference_runs.json").read_text())


MACHINE = RECORDED.pop("machine")
#: relative tolerance off the recording's SIMD targets (see the module docstring)
RTOL = 1e-12


def simd_targets():
    """NumPy's SIMD dispatch targets this process runs with (None where NumPy does not say)."""
    try:
        from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__
    except ImportError:                      # pragma: no cover - another NumPy layout
        return None
    return [f for f in __cpu_dispatch__ if __cpu_features__.get(f)]


SAME_MACHINE = simd_targets() == MACHINE["simd"] and np.__version__ == MACHINE["numpy"]


@pytest.mark.parametrize("name", sorted(RECORDED))
def test_a_run_with_proppant_gives_the_recorded_numbers(name):
    case = RECORDED[name]
    res = refsim.run(**case["scene"])
    want = case["result"]
    got = res.to_dict()
    for key in ("dt", "n_total", "n_proppant", "concentration", "time", "steps"):
        assert got[key] == want[key], (key, got[key], want[key])
    for key in ("v_av", "mu_eff", "parabola_deviation", "v_max", "v_av_layers"):
        if SAME_MACHINE:
            assert got[key] == want[key], (key, got[key], want[key])
        else:
            assert got[key] == pytest.approx(want[key], rel=RTOL, abs=0.0), key
    for key, digest in want["series_sha256"].items():
        arr = np.ascontiguousarray(np.asarray(res.series[key]), dtype=float)
        ref = np.asarray(want["series"][key], dtype=float)
        assert arr.size == ref.size, key
        if SAME_MACHINE:
            assert hashlib.sha256(arr.tobytes()).hexdigest() == digest, key
        else:
            scale = float(np.max(np.abs(ref))) if ref.size else 0.0
            np.testing.assert_allclose(np.ravel(arr), ref, rtol=RTOL, atol=RTOL * scale, err_msg=key)
