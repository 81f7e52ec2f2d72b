import json

import pytest

from training.cli import main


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


def _subparsers(parser, path=()):
    """(path, parser) of ``parser`` and of every subparser below it."""
    import argparse

    yield path, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _subparsers(sub, (*path, name))


def test_every_option_of_every_subcommand_has_a_help_text():
    import argparse
    import re

    from training.cli import SUBCOMMANDS, build_parser

    commands = {path: p for path, p in _subparsers(build_parser())}
    assert {(name,) for name, *_ in SUBCOMMANDS} | {("demo",), ("rollout",), ("envs",)} <= set(commands)
    missing = []
    for path, p in commands.items():
        assert p.format_help()  # every help string formats (a stray % would raise here)
        for action in p._actions:
            if isinstance(action, (argparse._HelpAction, argparse._SubParsersAction)):
                continue
            name = "/".join(action.option_strings) or action.dest
            text = (action.help or "").strip()
            words = set(re.findall(r"[a-z0-9]+", text.lower()))
            # a help that only restates the option's name ("--lr": "lr") says nothing
            if action.help == argparse.SUPPRESS or not text or words <= set(re.findall(r"[a-z0-9]+", name.lower())):
                missing.append(f"tensegrity-gym {' '.join(path)} {name}: {action.help!r}")
    assert not missing, "options without a real help text:\n" + "\n".join(missing)
