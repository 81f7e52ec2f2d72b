"""benchmarks/soak.py: a short soak per variant (the full 1e6 steps are the benchmark's default)."""

from __future__ import annotations

import pytest

from benchmark_scripts import load_benchmark


def _soak_module():
    return load_benchmark("soak")


@pytest.mark.slow
def test_short_soak_has_no_nan_no_divergence_and_no_leak(env_id):
    row = _soak_module().soak(env_id, steps=40_000, seconds=600, warmup=10_000, progress=False)
    assert row["steps"] == 40_000 and row["resets"] >= 40
    assert row["nan_observations"] == row["nan_rewards"] == row["divergences"] == 0
    assert row["rss_growth_mb"] < 5.0


def test_soak_counts_a_few_steps():
    row = _soak_module().soak("Tensegrity/SixBar-v0", steps=1500, seconds=60, warmup=500, progress=False)
    assert row["steps"] == 1500 and row["resets"] == 2 and row["truncations"] == 1 and row["steps_per_s"] > 0
