import json

import pytest

from tensegrity_gym.cli import main


def test_help_lists_commands(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    assert "demo" in out and "rollout" in out and "envs" in out


@pytest.mark.parametrize(
    "argv, message",
    [
        (["demo", "--env", "Tensegrity/Nope-v0"], "invalid choice"),
        (["demo", "--seconds", "-3"], "must be a positive number of seconds"),
        (["rollout", "--expert", "pid"], "invalid choice"),
        (["rollout", "--heading", "north"], "invalid float value"),
    ],
)
def test_bad_arguments_exit_with_a_message(argv, message, capsys):
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2
    assert message in capsys.readouterr().err


def test_envs_table(capsys):
    assert main(["envs"]) == 0
    out = capsys.readouterr().out
    assert "| `Tensegrity/SixBar-v0` | 24 | 98 | 44 |" in out


def test_demo_with_the_gait_writes_a_plot(tmp_path, capsys):
    assert main(["demo", "--expert", "gait", "--seconds", "0.5", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "SixBar-v0_track.png").stat().st_size > 10_000
    assert "distance" in capsys.readouterr().out


def test_rollout_writes_metrics(tmp_path):
    path = tmp_path / "m.json"
    assert main(["rollout", "--seconds", "0.3", "--json", str(path)]) == 0
    metrics = json.loads(path.read_text())
    assert metrics["duration_s"] == pytest.approx(0.3) and "solve_ms_median" in metrics
