"""Loading a policy folder runs no code from it (training.safe_files): planted pickles stay unopened."""

from __future__ import annotations

import base64
import json
import os
import pickle
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")

from training import load_policy  # noqa: E402
from training.safe_files import load_normalization, save_normalization  # noqa: E402

ROOT = Path(__file__).resolve().parents[2] / "pretrained" / "SixBar-v0"


class Payload:
    """Unpickling this creates ``marker``: proof that loading ran the file's code."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (Path.touch, (self.marker,))


def _copy(name: str, tmp_path: Path) -> Path:
    folder = tmp_path / name
    shutil.copytree(ROOT / name, folder)
    return folder


def test_a_planted_vecnormalize_pickle_is_refused_unopened(tmp_path):
    folder, marker = _copy("ppo", tmp_path), tmp_path / "PWNED"
    (folder / "vecnormalize.json").unlink()
    (folder / "vecnormalize.pkl").write_bytes(pickle.dumps(Payload(marker)))
    with pytest.raises(ValueError, match="vecnormalize.pkl is a pickle.*allow_pickle=True"):
        load_policy(folder)
    assert not marker.exists()


def _plant_in_model_zip(folder: Path, key: str, marker: Path) -> None:
    src = folder / "model.zip"
    with zipfile.ZipFile(src) as z:
        entries = {name: z.read(name) for name in z.namelist()}
    data = json.loads(entries["data"])
    data[key] = {":type:": "<class 'object'>", ":serialized:": base64.b64encode(pickle.dumps(Payload(marker))).decode()}
    entries["data"] = json.dumps(data).encode()
    with zipfile.ZipFile(src, "w") as z:
        for name, blob in entries.items():
            z.writestr(name, blob)


@pytest.mark.parametrize("key", ["lr_schedule", "observation_space", "evil"])
def test_pickles_inside_model_zip_are_never_unpickled(tmp_path, key):
    folder, marker = _copy("ppo", tmp_path), tmp_path / "PWNED"
    _plant_in_model_zip(folder, key, marker)
    if key == "evil":  # an entry SB3 does not write: refused, unopened
        with pytest.raises(ValueError, match="'evil' is a pickle that cannot be rebuilt safely"):
            load_policy(folder)
    else:  # an entry SB3 writes: rebuilt from JSON and the env, the planted pickle ignored
        policy = load_policy(folder)
        assert policy.observation_space.shape == (98,)
    assert not marker.exists()


def test_a_planted_legacy_torch_file_is_refused_unopened(tmp_path):
    import torch

    folder, marker = _copy("bc", tmp_path), tmp_path / "PWNED"
    (folder / "policy.safetensors").unlink()
    torch.save({"weights": Payload(marker)}, folder / "policy.pt")
    with pytest.raises(ValueError, match="policy.pt is not a readable BC/DAgger policy"):
        load_policy(folder)
    assert not marker.exists()


def test_allow_pickle_loads_a_trusted_legacy_folder_like_the_safe_one(tmp_path):
    import stable_baselines3

    safe = load_policy(ROOT / "ppo")
    folder = _copy("ppo", tmp_path)
    vn = load_normalization(folder / "vecnormalize.json", safe.observation_space, safe.action_space)
    (folder / "vecnormalize.json").unlink()
    with (folder / "vecnormalize.pkl").open("wb") as fh:
        pickle.dump(vn, fh)
    legacy = load_policy(folder, allow_pickle=True)
    obs = np.random.default_rng(0).normal(size=(16, 98)) * 0.1
    np.testing.assert_array_equal(legacy.predict(obs)[0], safe.predict(obs)[0])
    assert stable_baselines3.__version__


def test_normalization_round_trips_through_json(tmp_path):
    safe = load_policy(ROOT / "ppo")
    save_normalization(safe.vec_normalize, tmp_path / "n.json")
    again = load_normalization(tmp_path / "n.json", safe.observation_space, safe.action_space)
    assert again.ret_rms.count == safe.vec_normalize.ret_rms.count and again.norm_obs == safe.vec_normalize.norm_obs


@pytest.mark.parametrize("base", ["../../../elsewhere", "/etc", "../../bc"])
def test_a_pipeline_base_must_stay_inside_its_collection(tmp_path, base):
    collection = tmp_path / "SixBar-v0"
    collection.mkdir()
    folder = _copy("sensors", collection)
    spec = json.loads((folder / "pipeline.json").read_text())
    _copy(Path(spec["base"]).name, collection)
    load_policy(folder)  # its own base (../ppo): a sibling in the same collection
    (folder / "pipeline.json").write_text(json.dumps({**spec, "base": base}))
    with pytest.raises(ValueError, match="must be a relative path|leaves"):
        load_policy(folder)


def test_shipped_folders_hold_no_pickles():
    for path in ROOT.rglob("*"):
        assert path.suffix not in (".pkl", ".pt", ".pth"), f"{path}: a pickle-based file in a shipped policy"
    assert os.path.isfile(ROOT / "ppo" / "vecnormalize.json")
