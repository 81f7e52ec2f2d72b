"""Robust-control benchmark (thesis sec. 6.4, issue 12): iLQR vs minimax iDG under actuator disturbance.

Every run is one episode of ``--seconds`` (10 s) on ``Tensegrity/SixBar-v0`` with the point-mass
model, from a seeded start, for each preset x heading x controller x disturbance:

- controllers: ``ilqr`` (receding-horizon iLQR) and ``minimax`` (receding-horizon minimax iDG,
  ``--gamma``, ``--bound``), both on the true state for now (``observer=`` is the hook for the
  UKF rows of issue 12 item 4);
- disturbances (:class:`tensegrity_gym.wrappers.ActuatorDisturbance`, ``--magnitude`` of max
  cable speed): ``none``, ``random`` (white, uniform in +-magnitude), ``smooth`` (Ornstein-Uhlenbeck,
  1 s) and ``adversarial`` (a minimax iDG adversary's own worst case ``w*``, planned on the same
  observation: for the ``minimax`` controller its own, for ``ilqr`` a shadow minimax expert's).

Columns: speed along the command, lateral deviation (the final CoM offset across the command),
heading error, the rules of ``training.evaluate`` (CoM >= 0.75 x rest height, penetration <= 5 mm,
no termination), median / p95 solve time. Writes ``runs.csv`` and ``table.md`` to ``--out``.

    python benchmarks/robust.py --presets table_4_3 table_5_1 --headings 0 --disturbances random
    python benchmarks/robust.py --timing --presets table_4_3 table_5_1     # solve time, same states
"""

from __future__ import annotations

import argparse
import csv
import math
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import experts
import tensegrity_gym  # noqa: F401  (registers the envs)
from tensegrity_gym.episode import run_episode
from tensegrity_gym.wrappers import ActuatorDisturbance
from training.evaluate import MAX_PENETRATION_M, MIN_COM_HEIGHT_RATIO

CONTROLLERS = ("ilqr", "minimax")
DISTURBANCES = ("none", "random", "smooth", "adversarial")


def make_env(preset: str, heading_deg: float) -> gym.Env:
    """SixBar-v0 with ``preset``, commanded at ``heading_deg``; episodes are cut by ``run_episode``."""
    return gym.make("Tensegrity/SixBar-v0", preset=preset, heading=math.radians(heading_deg), max_episode_steps=10**9)


def run_one(preset: str, heading_deg: float, controller: str, disturbance: str, args: argparse.Namespace,
            seed: int) -> dict[str, Any]:  # fmt: skip
    """One episode; returns its row."""
    base = make_env(preset, heading_deg)
    steps = int(round(args.seconds / base.unwrapped.dt))
    minimax_kw = {"gamma": args.gamma, "disturbance_bound": args.bound}
    expert = experts.make(controller, base, **(minimax_kw if controller == "minimax" else {}))
    if disturbance == "none":
        env = base
    elif disturbance in ("random", "smooth"):
        env = ActuatorDisturbance(base, args.magnitude, mode="white" if disturbance == "random" else "smooth")
    else:  # the minimax adversary's w*: the controller's own plan, or a shadow minimax expert's
        if controller == "minimax":
            adversary = expert.adversary()
        else:
            adversary = experts.make("minimax", base, **minimax_kw).adversary(solve=True)
        env = ActuatorDisturbance(base, args.magnitude, mode=adversary)
    start = time.perf_counter()
    record = run_episode(env, expert, seed=seed, max_steps=steps)
    wall = time.perf_counter() - start
    s = record.summary(base)
    cmd = base.unwrapped.command
    com = np.array(record.com)
    disp = com[-1, :2] - com[0, :2]
    lateral = float(cmd[0] * disp[1] - cmd[1] * disp[0])
    within = (s["peak_penetration_m"] <= MAX_PENETRATION_M and s["min_com_height_ratio"] >= MIN_COM_HEIGHT_RATIO
              and not record.terminated)  # fmt: skip
    t = np.asarray(expert.solve_times) * 1e3
    return {
        "preset": preset, "heading_deg": heading_deg, "controller": controller, "disturbance": disturbance,
        "seed": seed, "speed_cm_s": 100 * s["speed_along_command_m_s"], "lateral_cm": 100 * lateral,
        "heading_error_deg": s["heading_error_deg"], "min_com_ratio": s["min_com_height_ratio"],
        "peak_penetration_mm": 1e3 * s["peak_penetration_m"], "within_rules": bool(within),
        "solve_ms_median": float(np.median(t)), "solve_ms_p95": float(np.percentile(t, 95)), "wall_s": wall,
    }  # fmt: skip


def solve_time_ratio(preset: str, args: argparse.Namespace, steps: int = 150, skip: int = 20) -> dict[str, float]:
    """Median solve time (ms) of iLQR and minimax on the same states: iLQR drives the robot (heading
    0), both plan from every state, interleaved (so machine load hits both alike)."""
    env = make_env(preset, 0.0)
    obs, _ = env.reset(seed=args.seed)
    ilqr = experts.make("ilqr", env)
    minimax = experts.make("minimax", env, gamma=args.gamma, disturbance_bound=args.bound)
    for _ in range(steps):
        action, _ = ilqr.predict(obs)
        minimax.predict(obs)
        obs, *_ = env.step(action)
    ti, tm = (np.asarray(e.solve_times[skip:]) * 1e3 for e in (ilqr, minimax))
    return {"preset": preset, "ilqr_ms": float(np.median(ti)), "minimax_ms": float(np.median(tm)),
            "ratio": float(np.median(tm) / np.median(ti))}  # fmt: skip


def table(rows: list[dict[str, Any]]) -> str:
    head = ("| preset | heading | controller | disturbance | speed cm/s | lateral cm | heading err deg | "
            "min CoM ratio | pen mm | rules | solve ms (median / p95) |\n" + "|---" * 11 + "|\n")  # fmt: skip
    lines = [
        f"| {r['preset']} | {r['heading_deg']:g} | {r['controller']} | {r['disturbance']} | {r['speed_cm_s']:.1f} | "
        f"{r['lateral_cm']:.1f} | {r['heading_error_deg']:.1f} | {r['min_com_ratio']:.2f} | "
        f"{r['peak_penetration_mm']:.1f} | {'yes' if r['within_rules'] else 'NO'} | "
        f"{r['solve_ms_median']:.1f} / {r['solve_ms_p95']:.1f} |"
        for r in rows
    ]
    return head + "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--presets", nargs="+", default=["table_5_1"], help="parameter presets (default table_5_1)")
    p.add_argument("--headings", nargs="+", type=float, default=[0.0], help="command headings, deg (default 0: +x)")
    p.add_argument("--controllers", nargs="+", choices=CONTROLLERS, default=list(CONTROLLERS))
    p.add_argument("--disturbances", nargs="+", choices=DISTURBANCES, default=["none", "random", "adversarial"])
    p.add_argument("--magnitude", type=float, default=0.1, help="disturbance bound, fraction of max cable speed")
    p.add_argument("--gamma", type=float, default=0.1, help="minimax disturbance price gamma")
    p.add_argument("--bound", type=float, default=0.1, help="minimax adversary's bound (fraction of max speed)")
    p.add_argument("--seconds", type=float, default=10.0, help="episode length (s)")
    p.add_argument("--seed", type=int, default=1, help="reset seed (start face, yaw, disturbance stream)")
    p.add_argument("--out", type=Path, default=Path("benchmarks/results/robust"), help="output folder")
    p.add_argument("--timing", action="store_true", help="only the solve-time comparison (same states)")
    args = p.parse_args(argv)
    if args.timing:
        for preset in args.presets:
            r = solve_time_ratio(preset, args)
            print(f"{preset}: iLQR {r['ilqr_ms']:.1f} ms, minimax {r['minimax_ms']:.1f} ms median per update "
                  f"(x{r['ratio']:.2f})")  # fmt: skip
        return
    rows = []
    for preset in args.presets:
        for heading in args.headings:
            for disturbance in args.disturbances:
                for controller in args.controllers:
                    rows.append(run_one(preset, heading, controller, disturbance, args, args.seed))
                    r = rows[-1]
                    print(f"{preset} {heading:g} deg {controller} {disturbance}: {r['speed_cm_s']:.1f} cm/s, "
                          f"rules {'yes' if r['within_rules'] else 'NO'}, solve {r['solve_ms_median']:.1f} ms",
                          flush=True)  # fmt: skip
    args.out.mkdir(parents=True, exist_ok=True)
    with open(args.out / "runs.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    md = table(rows)
    (args.out / "table.md").write_text(md)
    print(md)


if __name__ == "__main__":
    main()
