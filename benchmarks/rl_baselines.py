"""RL baselines: learning curves and held-out evaluation of SB3 run folders, beside the experts' numbers.

    python benchmarks/rl_baselines.py outputs/rl/ppo_sixbar outputs/rl/ppo_bc_sixbar outputs/rl/ppo_paired

For every run folder written by ``training.rl`` (``env.json``, ``model.zip``, ``eval/evaluations.npz``):
the training budget (env steps, wall time, recorded by ``training.rl``), the learning curve of the
periodic evaluations on held-out headings, and a fresh evaluation of the final model with
``training.evaluate`` (8 held-out headings x 10 s: speed along the command, episode return, the
acceptance rules). The reference column is the receding-horizon iLQR expert (point-mass model) on
the same headings and seeds, measured in the same run (``--no-expert`` skips it) and the thesis's
Table 4.4 MPC speed. Writes ``table.md``, ``summary.json`` and one ``learning_curves_<env>.png``
per env to ``--out``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

THESIS_CM_S = {"Tensegrity/SixBar-v0": 38.2, "Tensegrity/SixBarPaired-v0": 37.9}  # thesis Table 4.4, MPC


def learning_curve(run: Path) -> tuple[np.ndarray, np.ndarray] | None:
    """(timesteps, mean evaluation return) from ``run/eval/evaluations.npz``, or None."""
    f = run / "eval" / "evaluations.npz"
    if not f.is_file() and run.name == "best":  # OUT/best: the curve of the run it came from
        f = run.parent / "eval" / "evaluations.npz"
    if not f.is_file():
        return None
    data = np.load(f)
    return data["timesteps"], data["results"].mean(axis=1)


def _minutes(value: float) -> str:
    return "-" if not np.isfinite(value) else f"{value:.0f}"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("runs", nargs="+", help="training.rl run folders")
    p.add_argument("--out", default="benchmarks/results/rl_baselines")
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--no-expert", action="store_true", help="skip the expert reference evaluation")
    p.add_argument("--label", nargs="*", default=None, help="one label per run (default: the folder name)")
    args = p.parse_args(argv)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from training import load_policy
    from training.evaluate import evaluate

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    labels = args.label or [Path(r).name for r in args.runs]
    if len(labels) != len(args.runs):
        p.error("give one --label per run")
    rows, curves, experts = [], {}, {}
    for run, label in zip(map(Path, args.runs), labels):
        info = json.loads((run / "env.json").read_text())
        policy = load_policy(run)
        res = evaluate(policy, policy.env_id, policy.env_kwargs, seconds=args.seconds, square=False, progress=True)
        s = res["summary"]
        rows.append({"label": label, "run": str(run), "algo": info["algo"], "env_id": info["env_id"],
                     "init": "BC" if "--init-from-bc" in info.get("command", []) else "scratch",
                     "timesteps": info.get("timesteps"), "wall_time_min": (info.get("wall_time_s") or float("nan")) / 60,
                     "speed_cm_s": s["mean_speed_along_command_cm_s"], "return": s["mean_return"],
                     "pass": f"{round(s['pass_fraction'] * s['n_headings'])}/{s['n_headings']}",
                     "heading_error_deg": s["mean_abs_heading_error_deg"]})  # fmt: skip
        curve = learning_curve(run)
        if rows[-1]["timesteps"] is None and run.name == "best" and curve is not None:  # saved at its best evaluation
            rows[-1]["timesteps"] = int(curve[0][np.argmax(curve[1])])
        curves.setdefault(info["env_id"], []).append((label, curve))
        if not args.no_expert and info["env_id"] not in experts:
            e = evaluate("expert:ilqr", info["env_id"], expert_kwargs={"model": "point_mass"}, seconds=args.seconds,
                         square=False, progress=True)["summary"]  # fmt: skip
            experts[info["env_id"]] = e["mean_speed_along_command_cm_s"]
    lines = ["| env | run | algorithm | start | env steps | wall time (min, 2 cores) | speed along command (cm/s) | "
             "episode return | rules passed | iLQR expert (cm/s, same run) | thesis MPC (cm/s) |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in rows:
        ref = experts.get(r["env_id"], float("nan"))
        lines.append(f"| {r['env_id'].split('/')[-1]} | {r['label']} | {r['algo'].upper()} | {r['init']} | "
                     f"{r['timesteps'] or 0:,} | {_minutes(r['wall_time_min'])} | {r['speed_cm_s']:.1f} | {r['return']:.0f} | "
                     f"{r['pass']} | {ref:.1f} | {THESIS_CM_S.get(r['env_id'], float('nan'))} |")  # fmt: skip
    table = "\n".join(lines)
    print(table)
    (out / "table.md").write_text(table + "\n")
    (out / "summary.json").write_text(json.dumps({"runs": rows, "expert_cm_s": experts}, indent=2, default=str))
    for env_id, items in curves.items():
        fig, ax = plt.subplots(figsize=(7, 4))
        for label, curve in items:
            if curve is not None:
                ax.plot(curve[0], curve[1], marker=".", label=label)
        ax.set(xlabel="env steps", ylabel="mean evaluation return (held-out headings)", title=env_id)
        ax.grid(alpha=0.3)
        ax.legend()
        fig.tight_layout()
        path = out / f"learning_curves_{env_id.split('/')[-1]}.png"
        fig.savefig(path, dpi=120)
        plt.close(fig)
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
