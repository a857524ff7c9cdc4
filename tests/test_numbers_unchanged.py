"""A refactoring changes no number: a short PD and SPH run with proppant, against the results recorded in
tests/data/reference_runs.json (written by ``python tests/data/record_reference_runs.py
tests/data/reference_runs.json``; last by the code of commit 60caf49, equal to the bit to that of 73c9c4f
on the same machine).

Every number is compared to 1e-12 relative (:data:`RTOL`, argued in :func:`mismatches`): NumPy
picks its SIMD kernels at run time and does not promise the rounding of its reductions across machines
and memory alignments, and SPH's last bits follow them (measured: 1.2e-15 in the series after 150 steps
with AVX-512 on and off; an Intel Xeon against this file's AMD EPYC: 6e-16 in the parabola deviation;
two AMD EPYC machines with the same NumPy and SIMD targets: the last bit of mu_eff).  One check stays
bit-exact, PD on the recording's NumPy and SIMD targets (:data:`BIT_EXACT`), where refsim controls the
order of every sum.  A change that reorders sums on purpose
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
#: the one run whose every bit is compared, and only on the recording's NumPy and SIMD targets: PD sums
#: its pair forces with np.bincount, a sequential loop in pair order that refsim controls, and its
#: other operations are elementwise; SPH's kernel and pressure sums go through NumPy reductions whose
#: blocking NumPy does not promise across machines (seen: the last bit of SPH's mu_eff differing on
#: two AMD EPYC machines with the same NumPy and SIMD targets), so SPH is compared to RTOL everywhere.
BIT_EXACT = {"pd"}


def mismatches(res, want, exact: bool) -> list[str]:
    """The keys in which result ``res`` differs from the recording ``want``: counts and the step
    exactly; the scalars and series bit for bit when ``exact``, else to :data:`RTOL` relative (the
    series against their largest magnitude).  RTOL = 1e-12 is a thousand times the rounding of
    reordered sums over 150-300 steps (measured: 1e-15 in the series, 3e-16 in mu_eff) and a
    million times below what a physics constant changed by 1e-6 moves (checked by
    :func:`test_a_constant_changed_by_one_part_in_a_million_is_caught`)."""
    got, bad = res.to_dict(), []
    for key in ("dt", "n_total", "n_proppant", "concentration", "time", "steps"):
        if got[key] != want[key]:
            bad.append(key)
    for key in ("v_av", "mu_eff", "parabola_deviation", "v_max", "v_av_layers"):
        same = got[key] == want[key] if exact else got[key] == pytest.approx(want[key], rel=RTOL, abs=0.0)
        if not same:
            bad.append(key)
    for key, digest in want["series_sha256"].items():
        arr = np.ascontiguousarray(np.asarray(res.series[key]), dtype=float)
        ref = np.asarray(want["series"][key], dtype=float)
        if arr.size != ref.size:
            bad.append(key)
        elif exact:
            if hashlib.sha256(arr.tobytes()).hexdigest() != digest:
                bad.append(key)
        else:
            scale = float(np.max(np.abs(ref))) if ref.size else 0.0
            if not np.allclose(np.ravel(arr), ref, rtol=RTOL, atol=RTOL * scale):
                bad.append(key)
    return bad


@pytest.mark.parametrize("name", sorted(RECORDED))
def test_a_run_with_proppant_gives_the_recorded_numbers(name):
    case = RECORDED[name]
    res = refsim.run(**case["scene"])
    exact = SAME_MACHINE and name in BIT_EXACT
    assert mismatches(res, case["result"], exact) == [], f"{name} ({'bit-exact' if exact else f'rtol {RTOL}'})"


@pytest.mark.parametrize("name, module, constant", [("pd", "refsim_pd.params", "KT_OVER_D"),
                                                    ("sph", "refsim_sph.params", "BETA")])
def test_a_constant_changed_by_one_part_in_a_million_is_caught(name, module, constant, monkeypatch):
    """The tolerance is not so loose that physics slips through: the thermostat's temperature (PD) or
    the viscosity (SPH) changed by 1e-6 relative fails the comparison above."""
    import importlib
    mod = importlib.import_module(module)
    monkeypatch.setattr(mod, constant, getattr(mod, constant) * (1 + 1e-6))
    res = refsim.run(**RECORDED[name]["scene"])
    assert "mu_eff" in mismatches(res, RECORDED[name]["result"], exact=False)
