"""Datasets written by `ocirl collect`, read from Python."""

import subprocess

import numpy as np
import pytest

import ocirl


@pytest.fixture(scope="module")
def dataset_dir(ocirl_cli, tmp_path_factory):
    out = tmp_path_factory.mktemp("ds") / "demo"
    subprocess.run(
        [ocirl_cli, "collect", "--town", "town1", "--episodes", "2", "--tasks", "straight",
         "--noise", "-o", out],
        check=True,
        capture_output=True,
    )
    return out


def test_a_collected_dataset_reads_as_numpy_arrays(dataset_dir):
    ds = ocirl.load_dataset(dataset_dir)
    n = len(ds)
    assert n > 50 and ds.obs.shape == (n, 50) and ds.obs.dtype == np.float32
    assert ds.actions.shape == ds.applied_actions.shape == (n, 2)
    assert set(np.unique(ds.episode)) == {0, 1}
    assert ds.terminated.dtype == np.bool_ and ds.terminated.sum() == 2  # both reached the goal
    assert set(ds.reward_terms) == set(ds.manifest["reward"]["terms"])
    assert ds.manifest["format_version"] == 3 and ds.control_dt == 0.05
    # With steering noise the applied action differs from the expert's label on some steps.
    assert (ds.actions != ds.applied_actions).any()
    # The first observation is what the env shows after the episode's reset (collect's
    # `--tasks straight` is the env's straight route kind).
    env = ocirl.DriveEnv(town="town1", config={"episode": {"route_kind": "Straight"}})
    obs, _ = env.reset(options={"episode_seed": ds.manifest["sources"][0]["seeds"][0]})
    assert np.array_equal(obs, ds.obs[0])


def test_corrupt_and_interrupted_datasets_are_named(dataset_dir, tmp_path):
    import shutil

    broken = tmp_path / "broken"
    shutil.copytree(dataset_dir, broken)
    data = broken / "data.safetensors"
    raw = bytearray(data.read_bytes())
    raw[-1] ^= 0xFF
    data.write_bytes(bytes(raw))
    with pytest.raises(ocirl.DatasetError, match="data.safetensors: SHA-256 differs"):
        ocirl.load_dataset(broken)
    data.write_bytes(bytes(raw[:-10]))
    with pytest.raises(ocirl.DatasetError, match="truncated"):
        ocirl.load_dataset(broken)
    # A flag byte other than 0 or 1, with the hash and size made to match: the value check.
    import hashlib
    import json

    raw = bytearray((dataset_dir / "data.safetensors").read_bytes())
    n = int(np.frombuffer(raw[:8], "<u8")[0])
    header = json.loads(raw[8 : 8 + n])
    raw[8 + n + header["terminated"]["data_offsets"][0]] = 7
    data.write_bytes(bytes(raw))
    manifest = json.loads((broken / "manifest.json").read_text())
    manifest["data_sha256"] = hashlib.sha256(raw).hexdigest()
    manifest["data_bytes"] = len(raw)
    (broken / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(ocirl.DatasetError, match="`terminated` holds a value other than 0 or 1"):
        ocirl.load_dataset(broken)
    manifest["data_file"] = "../elsewhere.safetensors"
    (broken / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(ocirl.DatasetError, match="data_file must be"):
        ocirl.load_dataset(broken)
    del manifest["transitions"]
    manifest["data_file"] = "data.safetensors"
    (broken / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(ocirl.DatasetError, match="malformed dataset"):
        ocirl.load_dataset(broken)
    (broken / "manifest.json").unlink()
    with pytest.raises(ocirl.DatasetError, match="interrupted write"):
        ocirl.load_dataset(broken)
    with pytest.raises(ValueError, match="not a dataset directory"):
        ocirl.load_dataset(tmp_path)
