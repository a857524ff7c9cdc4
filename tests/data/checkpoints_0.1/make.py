import sys, refsim
from refsim import runner
from refsim.registry import get_method
for m, c in (("pd", 0.15), ("sph", 0.15)):
    sc = refsim.validate(refsim.Scene(method=m, concentration=c, n_particles=1024, seed=3, steps=300))
    run = runner.start_run(get_method(m), sc)
    run.advance(interrupted=lambda: 2 if run.sim.step_count >= 150 else None)
    print(m, run.sim.step_count, run.done)
    import os; os.makedirs(f"/tmp/oldck/{m}", exist_ok=True)
    run.save_checkpoint(f"/tmp/oldck/{m}")
    whole = refsim.run(sc)
    print(m, "mu_eff", repr(whole.mu_eff), repr(whole.v_av))
