"""Record the numbers of a short PD and SPH run with proppant for tests/test_numbers_unchanged.py (issue 16:
a refactoring changes no number), with the NumPy SIMD targets of the machine that recorded them (the
bits of SPH depend on them).  Usage: python tests/data/record_reference_runs.py tests/data/reference_runs.json"""
import json, sys, hashlib
import numpy as np
import refsim

CASES = {
    "pd": dict(method="pd", concentration=0.15, n_particles=1600, seed=3, steps=300),
    "sph": dict(method="sph", concentration=0.15, n_particles=1600, seed=3, steps=150),
}
out = {}
for name, kw in CASES.items():
    r = refsim.run(**kw)
    d = r.to_dict(with_series=True)
    rec = {k: d[k] for k in ("v_av", "mu_eff", "parabola_deviation", "v_max", "v_av_layers", "dt",
                             "n_total", "n_proppant", "concentration", "time", "steps")}
    ser = {k: np.asarray(v) for k, v in r.series.items()}
    rec["series"] = {k: [float(x) for x in np.ravel(v)] for k, v in sorted(ser.items())}
    rec["series_sha256"] = {k: hashlib.sha256(np.ascontiguousarray(v, dtype=float).tobytes()).hexdigest()
                            for k, v in sorted(ser.items())}
    out[name] = {"scene": kw, "result": rec}
from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__
out["machine"] = {"numpy": np.__version__, "simd": [f for f in __cpu_dispatch__ if __cpu_features__.get(f)]}
json.dump(out, open(sys.argv[1], "w"), indent=1)
