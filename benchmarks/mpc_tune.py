"""MPC tuning harness (benchmarks/mpc.md); seeds 100+.

    python benchmarks/mpc_tune.py ENV SECONDS JSON_KWARGS [HEADINGS...]
"""
import json, sys, time
import numpy as np
from training.evaluate import evaluate
env = sys.argv[1]; secs = float(sys.argv[2]); kw = json.loads(sys.argv[3])
heads = [float(h) for h in sys.argv[4:]] or [0, 90, 200, 300]
if "weights" in kw:
    from experts.mpc import MPCWeights
    kw["weights"] = MPCWeights(**kw["weights"])
t = time.time()
r = evaluate("expert:mpc", env_id=f"Tensegrity/{env}", headings_deg=heads, seconds=secs, square=False,
             seed=100, expert_kwargs=kw)
runs = r["runs"]
sp = [x["speed_along_command_cm_s"] for x in runs]
print(f"{env} {sys.argv[3]} speed {np.mean(sp):.1f} [{' '.join(f'{s:.0f}' for s in sp)}] "
      f"pass {r['summary']['pass_fraction']:.2f} minh {min(x['min_com_height_ratio'] for x in runs):.2f} "
      f"pen {max(x['peak_penetration_mm'] for x in runs):.1f}mm med {r['summary'].get('inference_us_median',0)/1000:.2f}ms "  # noqa: E501
      f"p95 {r['summary'].get('inference_us_p95',0)/1000:.2f}ms wall {time.time()-t:.0f}s", flush=True)
