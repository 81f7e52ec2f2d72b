"""Throughput of every registered tensegrity env beside raw MuJoCo and Gymnasium's Ant-v5.

Prints one table measured in this run (each rate the best of three runs): env steps/s (single env, random actions), raw
``mj_step`` on the env's own model with the same substeps (as env-step equivalents), the env's
overhead over raw MuJoCo, the ratio to Ant-v5, and batched throughput with
``gym.make_vec(..., vectorization_mode="async")`` and ``mujoco.rollout``.

    python benchmarks/throughput.py [--steps 5000] [--workers 2]
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import mujoco
import numpy as np
from mujoco import rollout

import tensegrity_gym


REPEATS = 3  # every rate is the best of this many runs (the machine is shared and noisy)


def env_rate(env_id: str, steps: int, **kwargs) -> float:
    """Env steps/s with uniformly random actions, resetting at episode ends."""
    env = gym.make(env_id, **kwargs)
    env.reset(seed=0)
    actions = np.random.default_rng(0).uniform(-1, 1, (steps, *env.action_space.shape)).astype(np.float32)
    for a in actions[:200]:  # warm-up
        env.step(a)
    best = 0.0
    for _ in range(REPEATS):
        env.reset(seed=0)
        start = time.perf_counter()
        for a in actions:
            _, _, terminated, truncated, _ = env.step(a)
            if terminated or truncated:
                env.reset()
        best = max(best, steps / (time.perf_counter() - start))
    env.close()
    return best


def raw_rate(env_id: str, steps: int) -> float:
    """``mj_step(nstep=frame_skip)`` per second on the env's model with random controls."""
    env = gym.make(env_id)
    env.reset(seed=0)
    u = env.unwrapped
    model, data = u.model, u.data
    lo, hi = model.actuator_ctrlrange.T
    ctrl = np.random.default_rng(0).uniform(lo, hi, (steps, model.nu))
    best = 0.0
    for _ in range(REPEATS):
        env.reset(seed=0)
        start = time.perf_counter()
        for c in ctrl:
            data.ctrl[:] = c
            mujoco.mj_step(model, data, nstep=u.frame_skip)
        best = max(best, steps / (time.perf_counter() - start))
    return best


def vector_rate(env_id: str, steps: int, workers: int) -> float:
    envs = gym.make_vec(env_id, num_envs=workers, vectorization_mode="async")
    envs.reset(seed=0)
    envs.action_space.seed(0)
    actions = [envs.action_space.sample() for _ in range(steps // workers)]
    start = time.perf_counter()
    for a in actions:
        envs.step(a)
    rate = len(actions) * workers / (time.perf_counter() - start)
    envs.close()
    return rate


def rollout_rate(env_id: str, steps: int, workers: int) -> float:
    """``mujoco.rollout`` of ``workers`` trajectories in threads, env-step equivalents per second."""
    env = gym.make(env_id)
    env.reset(seed=0)
    u = env.unwrapped
    model, data = u.model, u.data
    n = max(1, steps // workers) * u.frame_skip
    state = np.zeros(mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_FULLPHYSICS))
    mujoco.mj_getState(model, data, state, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    lo, hi = model.actuator_ctrlrange.T
    ctrl = np.random.default_rng(0).uniform(lo, hi, (workers, n, model.nu))
    datas = [mujoco.MjData(model) for _ in range(workers)]
    with rollout.Rollout(nthread=workers) as r:
        start = time.perf_counter()
        r.rollout([model] * workers, datas, np.tile(state, (workers, 1)), ctrl)
        elapsed = time.perf_counter() - start
    return workers * n / u.frame_skip / elapsed


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=5000, help="env steps per measurement (default 5000)")
    parser.add_argument("--workers", type=int, default=2, help="async workers / rollout threads (default 2)")
    args = parser.parse_args(argv)

    ant = env_rate("Ant-v5", args.steps)
    print(f"Gymnasium Ant-v5: {ant:,.0f} env steps/s (frame_skip 5)\n")
    header = f"| env | env steps/s | raw mj_step (same substeps) | env overhead | × Ant-v5 | async ×{args.workers} | rollout ×{args.workers} |"
    print(header)
    print("|" + "---|" * 7)
    for env_id in tensegrity_gym.ENV_IDS:
        env = env_rate(env_id, args.steps)
        raw = raw_rate(env_id, args.steps)
        vec = vector_rate(env_id, args.steps, args.workers)
        roll = rollout_rate(env_id, args.steps, args.workers)
        print(
            f"| {env_id} | {env:,.0f} | {raw:,.0f} | {raw / env - 1:+.0%} | {env / ant:.2f} | {vec:,.0f} | {roll:,.0f} |",
            flush=True,
        )
    print("\nenv overhead = time per env step / time of frame_skip raw mj_step calls - 1")


if __name__ == "__main__":
    main()
