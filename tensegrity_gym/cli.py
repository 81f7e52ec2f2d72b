"""Command line: ``tensegrity-gym demo`` and ``tensegrity-gym envs`` (``--help`` on each)."""

from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path

import numpy as np


def _plot_track(record, path: Path, title: str, dt: float, rest_height: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    com = np.array(record.com)
    cmd = record.command[0]
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, 4.5))
    ax.plot(com[:, 0], com[:, 1], "r-", lw=1.5, label="centre of mass")
    ax.plot(*com[0, :2], "ko", label="start")
    reach = max(0.3, float(np.linalg.norm(com[-1, :2] - com[0, :2])))
    ax.annotate("", xy=com[0, :2] + reach * cmd, xytext=com[0, :2], arrowprops={"arrowstyle": "->", "color": "tab:blue"})
    ax.plot([], [], color="tab:blue", label="command")
    ax.set(xlabel="x (m)", ylabel="y (m)", title=title, aspect="equal")
    ax.legend(loc="best")
    ax.grid(alpha=0.3)
    t = np.arange(len(record.com_height)) * dt
    bx.plot(t, np.array(record.com_height) / rest_height, label="CoM height / rest height")
    bx.axhline(0.75, color="k", ls="--", lw=0.8, label="health limit")
    bx.set(xlabel="time (s)", ylabel="ratio", title="centre-of-mass height")
    bx.legend(loc="best")
    bx.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _write_video(frames: list[np.ndarray], path: Path, fps: int) -> Path:
    import imageio.v2 as imageio

    try:
        imageio.mimsave(path, frames, fps=fps, macro_block_size=1)
        return path
    except Exception:  # no ffmpeg backend: fall back to an animated GIF (pillow)
        gif = path.with_suffix(".gif")
        imageio.mimsave(gif, frames[::2], duration=2000 / fps, loop=0)
        return gif


def demo(args: argparse.Namespace) -> int:
    if args.video:
        os.environ.setdefault("MUJOCO_GL", "egl")
    import gymnasium as gym

    import tensegrity_gym  # noqa: F401
    from tensegrity_gym.episode import run_episode
    from tensegrity_gym.gaits import RollingGait

    kwargs = {"heading": math.radians(args.heading)}
    if args.video:
        kwargs.update(render_mode="rgb_array", width=640, height=480)
    env = gym.make(args.env, max_episode_steps=int(round(args.seconds * 100)), **kwargs)
    u = env.unwrapped
    policy = RollingGait(env)
    print(f"{args.env}: settled at rest, centre of mass {u.rest_com_height * 100:.1f} cm above the ground; "
          f"rolling toward {args.heading:.0f} deg for {args.seconds:g} s with the open-loop gait")  # fmt: skip
    frame_every = max(1, int(round(1 / (u.dt * 30))))  # ~30 fps video
    record = run_episode(env, policy, seed=args.seed, render_every=frame_every if args.video else 0, progress=True)
    s = record.summary(env)
    print(
        f"distance {s['distance_m']:.2f} m in {s['duration_s']:.1f} s | speed along command "
        f"{s['speed_along_command_m_s'] * 100:.1f} cm/s | heading error {s['heading_error_deg']:.0f} deg | "
        f"min CoM height {s['min_com_height_ratio']:.2f} x rest | peak penetration "
        f"{s['peak_penetration_m'] * 1000:.1f} mm | peak tension {s['peak_cable_tension_N']:.0f} N"
    )
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    stem = args.env.split("/")[-1]
    plot = out / f"{stem}_track.png"
    _plot_track(record, plot, f"{args.env}, heading {args.heading:.0f} deg", u.dt, u.rest_com_height)
    print(f"wrote {plot}")
    if args.video:
        video = _write_video(record.frames, out / f"{stem}.mp4", fps=int(round(1 / (u.dt * frame_every))))
        print(f"wrote {video}")
    env.close()
    return 0


def envs(args: argparse.Namespace) -> int:
    import gymnasium as gym

    import tensegrity_gym

    print("| id | motors | state obs | sensor obs | default preset |")
    print("|---|---|---|---|---|")
    for env_id, kw in tensegrity_gym.ENV_IDS.items():
        a = gym.make(env_id)
        b = gym.make(env_id, obs_mode="sensors")
        print(f"| `{env_id}` | {a.action_space.shape[0]} | {a.observation_space.shape[0]} | "
              f"{b.observation_space.shape[0]} | {kw.get('preset', 'table_4_3')} |")  # fmt: skip
    return 0


def build_parser() -> argparse.ArgumentParser:
    import tensegrity_gym

    parser = argparse.ArgumentParser(prog="tensegrity-gym", description="Tensegrity robots on MuJoCo for Gymnasium.")
    parser.add_argument("--version", action="version", version=tensegrity_gym.__version__)
    sub = parser.add_subparsers(dest="command", required=True)

    d = sub.add_parser("demo", help="settle a robot and roll it with the open-loop gait; plot (and film) it")
    d.add_argument("--env", default="Tensegrity/SixBar-v0", choices=sorted(tensegrity_gym.ENV_IDS), help="env id")
    d.add_argument("--heading", type=float, default=0.0, help="commanded heading in degrees (default 0 = +x)")
    d.add_argument("--seconds", type=_positive, default=10.0, help="episode length in seconds (default 10)")
    d.add_argument("--seed", type=int, default=0, help="seed of the initial face and yaw (default 0)")
    d.add_argument("--out", default="outputs/demo", help="folder for the plot and video (default outputs/demo)")
    d.add_argument("--video", action="store_true", help="also render an MP4 (GIF without ffmpeg); uses MUJOCO_GL=egl")
    d.set_defaults(func=demo)

    e = sub.add_parser("envs", help="list the registered environments and their spaces")
    e.set_defaults(func=envs)
    return parser


def _positive(text: str) -> float:
    value = float(text)
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a positive number of seconds, got {text}")
    return value


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
