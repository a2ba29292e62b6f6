"""read_scenes and waypoint_grids against the scene goldens (Waymo's own grids and the authors'
preprocessing, tests/golden/scenes/)."""

import json

import numpy as np
import pytest
import strajnet

from conftest import IDS, RECORDS, golden

C = slice(128, 384)  # the paper grid inside the authors' 512 grid


def test_layout(scenes):
    assert [s["scenario_id"] for s in scenes] == IDS
    s = scenes[0]
    expected = {
        "input.ogm": (np.uint8, (1, 256, 256, 11, 2)),
        "input.map_image": (np.float32, (1, 256, 256, 3)),
        "input.vec_flow": (np.float32, (1, 256, 256, 2)),
        "input.actors": (np.float32, (1, 48, 11, 8)),
        "input.occl_actors": (np.float32, (1, 16, 11, 8)),
        "scene.map_rgb": (np.uint8, (1, 256, 256, 3)),
        "truth.observed_occupancy": (np.uint8, (1, 8, 256, 256)),
        "truth.occluded_occupancy": (np.uint8, (1, 8, 256, 256)),
        "truth.flow_origin_occupancy": (np.uint8, (1, 8, 256, 256)),
        "truth.flow": (np.float32, (1, 8, 256, 256, 2)),
    }
    assert set(s) == set(expected) | {"scenario_id"}
    for k, (dt, shape) in expected.items():
        assert s[k].dtype == dt and s[k].shape == shape, k


@pytest.mark.parametrize("i", [0, 1, 2])
def test_truth_equals_waymos_grids(scenes, i):
    g, _ = golden(f"scenes/record-{i}-grids.safetensors.gz")
    s = scenes[i]
    for name in ["observed_occupancy", "occluded_occupancy", "flow_origin_occupancy"]:
        np.testing.assert_array_equal(s[f"truth.{name}"][0], g[f"waypoints/vehicles/{name}"][..., 0], err_msg=name)
    np.testing.assert_array_equal(s["truth.flow"][0], g["waypoints/vehicles/flow"])


@pytest.mark.parametrize("i", [0, 1, 2])
def test_inputs_equal_the_authors_preprocessing(scenes, i):
    a, _ = golden(f"scenes/record-{i}-inputs.safetensors.gz")
    s = scenes[i]
    np.testing.assert_array_equal(s["input.ogm"][0], a["ogm"][C, C])
    np.testing.assert_array_equal(s["input.vec_flow"][0], a["vec_flow"][C, C])
    np.testing.assert_array_equal(s["input.actors"][0], a["actors"].astype(np.float32))
    np.testing.assert_array_equal(s["input.occl_actors"][0], a["occl_actors"].astype(np.float32))
    # The gt_* of the authors' pipeline, cropped as train.py crops them.
    np.testing.assert_array_equal(s["truth.observed_occupancy"][0], a["gt_obs_ogm"][:, C, C, 0])
    # Our own map raster against their matplotlib one: pixels whose three channels all agree.
    agree = np.mean(np.all(s["scene.map_rgb"][0] == a["map_image"], axis=-1))
    assert agree > 0.994, agree
    # map_image is the raster read as train.py reads it: int8 codes / 256.
    np.testing.assert_array_equal(s["input.map_image"], s["scene.map_rgb"].view(np.int8).astype(np.float32) / 256)


def test_challenge_preset_equals_the_authors_512_grid():
    scenes = list(strajnet.read_scenes(RECORDS, preset="challenge", limit=2))
    assert len(scenes) == 2
    for i, s in enumerate(scenes):
        a, _ = golden(f"scenes/record-{i}-inputs.safetensors.gz")
        assert s["input.ogm"].shape == (1, 512, 512, 11, 2)
        np.testing.assert_array_equal(s["input.ogm"][0], a["ogm"])
        np.testing.assert_array_equal(s["input.vec_flow"][0], a["vec_flow"])
        assert s["truth.flow"].shape == (1, 8, 256, 256, 2)


@pytest.mark.parametrize("agent_type", ["vehicles", "pedestrians", "cyclists"])
def test_waypoint_grids_equal_waymos(agent_type):
    grids = list(strajnet.waypoint_grids(RECORDS, agent_type=agent_type))
    assert [g["scenario_id"] for g in grids] == IDS
    for i, w in enumerate(grids):
        g, _ = golden(f"scenes/record-{i}-grids.safetensors.gz")
        for name in ["observed_occupancy", "occluded_occupancy", "flow_origin_occupancy"]:
            assert w[f"truth.{name}"].dtype == np.uint8
            np.testing.assert_array_equal(w[f"truth.{name}"][0], g[f"waypoints/{agent_type}/{name}"][..., 0])
        np.testing.assert_array_equal(w["truth.flow"][0], g[f"waypoints/{agent_type}/flow"])


def test_several_files_shards_and_limits(tmp_path):
    import gzip

    plain = tmp_path / "plain.tfrecord"
    plain.write_bytes(gzip.open(RECORDS).read())
    both = [RECORDS, plain]  # gzip and plain, 6 records
    assert strajnet.count_records(both) == 6
    ids = [s["scenario_id"] for s in strajnet.waypoint_grids(both)]
    assert ids == IDS + IDS
    # Shards K/N of all files in order, as `strajnet eval --shard`; their union is everything.
    parts = [[g["scenario_id"] for g in strajnet.waypoint_grids(both, shard=(k, 4))] for k in range(4)]
    assert parts == [[IDS[0], IDS[1]], [IDS[1], IDS[2]], [IDS[2]], [IDS[0]]]
    assert [g["scenario_id"] for g in strajnet.waypoint_grids(both, limit=4)] == IDS + IDS[:1]
    assert [g["scenario_id"] for g in strajnet.waypoint_grids(both, shard=(1, 2), limit=4)] == [IDS[1], IDS[0]]
    assert list(strajnet.read_scenes(plain, limit=0)) == []
    # A dict of one file is the same whether the file was gzip-compressed or not.
    a, b = next(iter(strajnet.read_scenes(RECORDS))), next(iter(strajnet.read_scenes(plain)))
    for k in a:
        if k != "scenario_id":
            np.testing.assert_array_equal(a[k], b[k])


def test_abandoned_iterators_and_files_round_trip(tmp_path, scenes):
    # Dropping an iterator part way stops its reader thread; a new one starts afresh.
    for _ in range(3):
        it = strajnet.read_scenes(RECORDS)
        assert next(it)["scenario_id"] == IDS[0]
        del it
    # A scene dict written with strajnet.save is a scene file: strajnet.load gives it back.
    path = tmp_path / "scene.safetensors.gz"
    strajnet.save(path, scenes[1], metadata={"scenario_ids": json.dumps([scenes[1]["scenario_id"]])})
    back, meta = strajnet.load(path, with_metadata=True)
    assert json.loads(meta["scenario_ids"]) == [IDS[1]]
    assert set(back) == set(scenes[1]) - {"scenario_id"}
    for k, v in back.items():
        assert v.dtype == scenes[1][k].dtype
        np.testing.assert_array_equal(v, scenes[1][k])
