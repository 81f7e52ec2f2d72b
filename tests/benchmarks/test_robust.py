"""benchmarks/robust.py: every controller x disturbance row runs (a few steps) and the table renders."""

from __future__ import annotations

import importlib.util
from pathlib import Path

ROBUST = Path(__file__).resolve().parents[2] / "benchmarks" / "robust.py"


def _robust_module():
    spec = importlib.util.spec_from_file_location("robust", ROBUST)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_robust_benchmark_rows(tmp_path, capsys):
    robust = _robust_module()
    robust.main(["--presets", "table_5_1", "--seconds", "0.04", "--disturbances", *robust.DISTURBANCES,
                 "--out", str(tmp_path)])  # fmt: skip
    table = (tmp_path / "table.md").read_text()
    assert table.count("\n") == 2 + 2 * len(robust.DISTURBANCES)
    assert (tmp_path / "runs.csv").exists() and "adversarial" in capsys.readouterr().out
