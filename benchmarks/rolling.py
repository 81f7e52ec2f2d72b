"""Rolling benchmark: every variant x expert x model over several headings, beside thesis Table 4.4.

Each run is one 10 s episode (preset Table 4.3, flat ground) from a seeded initial face and yaw.
Prints a markdown table (means over headings) and writes per-run CSV, the table and a plot of
the centre-of-mass tracks (thesis Fig. 4.2 / 4.10 style) to ``--out``.

    python benchmarks/rolling.py --variants SixBar --experts ilqr --models point_mass --headings 8
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
from tqdm import tqdm

import experts
import tensegrity_gym  # noqa: F401
from tensegrity_gym.episode import run_episode

VARIANTS = {
    "SixBar": "Tensegrity/SixBar-v0",
    "SixBarPaired": "Tensegrity/SixBarPaired-v0",
    "SixBarUnderactuated": "Tensegrity/SixBarUnderactuated-v0",
    "CenterPayload": "Tensegrity/CenterPayload-v0",
}
# Thesis Table 4.4 (MPC, preset 4.3, 10 s) and its costs of transport (65 % motor efficiency).
THESIS = {
    "SixBar": {"speed_cm_s": 38.2, "cot": 159.9},
    "SixBarPaired": {"speed_cm_s": 37.9, "cot": 30.7},
    "SixBarUnderactuated": {"speed_cm_s": 18.1, "cot": None},
    "CenterPayload": {"speed_cm_s": None, "cot": None},
}


def run_one(variant: str, expert: str, model: str, heading_deg: float, seed: int, seconds: float) -> dict:
    env = gym.make(VARIANTS[variant], heading=math.radians(heading_deg), max_episode_steps=int(round(seconds * 100)))
    kwargs = {} if expert == "gait" else {"model": model}
    policy = experts.make(expert, env, **kwargs)
    start = time.perf_counter()
    record = run_episode(env, policy, seed=seed)
    wall = time.perf_counter() - start
    s = record.summary(env)
    times = np.array(getattr(policy, "solve_times", [np.nan])) * 1000
    s.update(
        variant=variant, expert=expert, model=model if expert != "gait" else "-", heading_deg=heading_deg, seed=seed,
        solve_ms_median=float(np.median(times)), solve_ms_p95=float(np.percentile(times, 95)), wall_s=wall,
        track=np.array(record.com)[:, :2],
    )  # fmt: skip
    env.close()
    return s


def table(rows: list[dict]) -> str:
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault((r["variant"], r["expert"], r["model"]), []).append(r)
    lines = [
        "| variant | expert | model | runs | speed along cmd (cm/s) | thesis (cm/s) | normalised | |heading err| (deg) | "
        "min CoM / rest | max rest dev (cm) | mean / peak total tension (N) | CoT (J/(m kg)) | thesis CoT | "
        "peak penetration (mm) | solve median / p95 (ms) | terminated |",
        "|" + "---|" * 16,
    ]
    for (variant, expert, model), rs in groups.items():
        m = lambda k: float(np.nanmean([r[k] for r in rs]))  # noqa: E731
        ref = THESIS[variant]
        lines.append(
            f"| {variant} | {expert} | {model} | {len(rs)} | {m('speed_along_command_m_s') * 100:.1f} "
            f"(min {min(r['speed_along_command_m_s'] for r in rs) * 100:.1f}) | {ref['speed_cm_s'] or '-'} | "
            f"{m('normalized_speed'):.3f} | {np.nanmean([abs(r['heading_error_deg']) for r in rs]):.0f} | "
            f"{min(r['min_com_height_ratio'] for r in rs):.2f} | {m('max_rest_deviation_m') * 100:.1f} | "
            f"{m('mean_total_tension_N'):.0f} / {max(r['peak_total_tension_N'] for r in rs):.0f} | "
            f"{m('cost_of_transport_J_per_m_kg'):.1f} | {ref['cot'] or '-'} | "
            f"{max(r['peak_penetration_m'] for r in rs) * 1000:.1f} | {m('solve_ms_median'):.1f} / {m('solve_ms_p95'):.1f} | "
            f"{sum(int(r['terminated']) for r in rs)} |"
        )
    return "\n".join(lines)


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups = sorted({(r["variant"], r["expert"], r["model"]) for r in rows})
    fig, axes = plt.subplots(1, len(groups), figsize=(4.5 * len(groups), 4.5), squeeze=False)
    for ax, g in zip(axes[0], groups):
        for r in (r for r in rows if (r["variant"], r["expert"], r["model"]) == g):
            t = r["track"] - r["track"][0]
            (line,) = ax.plot(t[:, 0], t[:, 1], lw=1)
            h = math.radians(r["heading_deg"])
            ax.plot([0, 4 * math.cos(h)], [0, 4 * math.sin(h)], ls=":", color=line.get_color(), lw=0.8)
        ax.set(title=" / ".join(g), xlabel="x (m)", ylabel="y (m)", aspect="equal", xlim=(-5, 5), ylim=(-5, 5))
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    p.add_argument("--experts", nargs="+", default=["ilqr", "mpc"], choices=list(experts.EXPERTS))
    p.add_argument("--models", nargs="+", default=["point_mass", "mujoco"], choices=["point_mass", "mujoco"])
    p.add_argument("--headings", type=int, default=8, help="evenly spaced headings (default 8)")
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--seed", type=int, default=0, help="first seed; run i uses seed + i (initial face and yaw)")
    p.add_argument("--out", default="benchmarks/results/rolling")
    args = p.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    combos = [
        (v, e, m, 360.0 * i / args.headings, args.seed + i)
        for v in args.variants for e in args.experts for m in (args.models if e != "gait" else ["-"])
        for i in range(args.headings)
    ]  # fmt: skip
    rows = [run_one(*c, seconds=args.seconds) for c in tqdm(combos, desc="runs", unit="run")]
    out = Path(args.out)
    keys = [k for k in rows[0] if k != "track"]
    with open(out / "runs.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        w.writerows({k: r[k] for k in keys} for r in rows)
    md = table(rows)
    (out / "table.md").write_text(md + "\n")
    plot(rows, out / "tracks.png")
    print(md)
    print(f"\nwrote {out / 'runs.csv'}, {out / 'table.md'}, {out / 'tracks.png'}")


if __name__ == "__main__":
    main()
