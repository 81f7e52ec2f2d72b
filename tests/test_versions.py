"""tensegrity_gym.versions: the engine record every policy and result carries, and its mismatch warning."""

from __future__ import annotations

import warnings

import mujoco
import pytest

from tensegrity_gym.versions import EngineMismatchWarning, check_engine, engine_versions, versions_line


def test_engine_versions_are_the_installed_distributions():
    versions = engine_versions()
    assert versions["mujoco"] == mujoco.__version__
    assert list(versions)[0] == "mujoco" and "gymnasium" in versions and "tensegrity-gym" in versions
    assert versions_line(versions).startswith(f"mujoco {mujoco.__version__} · ")


def test_check_engine_warns_on_another_or_an_unknown_mujoco_only():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_engine({"mujoco": mujoco.__version__, "torch": "0.0"}, "run A")  # only MuJoCo decides
    running = mujoco.__version__
    with pytest.warns(EngineMismatchWarning, match=rf"run B was made with mujoco 1\.2\.3, running mujoco {running}"):
        check_engine({"mujoco": "1.2.3"}, "run B")
    with pytest.warns(EngineMismatchWarning, match="run C does not record the MuJoCo version"):
        check_engine(None, "run C")
