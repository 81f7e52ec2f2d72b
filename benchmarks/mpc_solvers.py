"""LP/QP solvers on the same 30 LPs of one SixBar-v0 MPC episode (heading 0, seed 100).

Solve times, success and objective per solver option set (benchmarks/mpc.md)."""
import time, numpy as np, gymnasium as gym, tensegrity_gym
from experts.mpc import MPCExpert, MPCWeights, snap_to_ground, feasible_input
env = gym.make("Tensegrity/SixBar-v0", task="heading", heading=None)
ex = MPCExpert(env)
env.reset(seed=100, options={"heading": 0.0})
cases = []
for i in range(120):
    a, _ = ex.predict(); env.step(a)
    if i % 4 == 0:
        x = ex.source.state(None); x, sh = snap_to_ground(ex.model, x, ex._depth, ex._reach)
        rest = ex.model.rest_lengths(x)[0]
        cases.append((x, feasible_input(ex.u_prev, rest, ex.rest_low, ex.rest_high, ex.rate), ex.min_height - sh))
cmd = env.unwrapped.command
opts = {
 "highs old default (choose, presolve)": ("highs", {"highs": {"output_flag": False}}),
 "highs simplex": ("highs", {"highs": {"output_flag": False, "solver": "simplex"}}),
 "highs ipm": ("highs", {"highs": {"output_flag": False, "solver": "ipm"}}),
 "highs simplex nopresolve": ("highs", {"highs": {"output_flag": False, "solver": "simplex", "presolve": "off"}}),
 "highs dual-simplex strat1": ("highs", {"highs": {"output_flag": False, "solver": "simplex", "simplex_strategy": 1, "presolve": "off"}}),  # noqa: E501
 "highs primal strat4": ("highs", {"highs": {"output_flag": False, "solver": "simplex", "simplex_strategy": 4, "presolve": "off"}}),  # noqa: E501
 "osqp LP": ("osqp", None),

 "osqp QP w_u 0.01": ("osqp", None, 0.01),

}
ref = None
for name, spec in opts.items():
    s, o = spec[:2]
    wu = spec[2] if len(spec) > 2 else 0.0
    ex2 = MPCExpert(env, solver=s, solver_options=o, weights=MPCWeights(neutral=0.3, input=wu))
    ts, objs, ok = [], [], 0
    for x, u0, mh in cases:
        ex2.mpc.min_height = mh
        sol = ex2.mpc.solve(x, u0, cmd)
        ts.append(sol.times["solve"]); objs.append(sol.objective); ok += sol.success
    objs = np.array(objs)
    if ref is None: ref = objs
    print(f"{name:28s} solve median {1000*np.median(ts):.2f} ms p95 {1000*np.percentile(ts,95):.2f} ok {ok}/{len(cases)} max|obj-ref| {np.nanmax(np.abs(objs-ref)):.2e}", flush=True)  # noqa: E501
