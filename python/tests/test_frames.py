"""Frames as dicts: a record read as a frame gives the inputs read_scenes gives, a frame built by
hand from plain arrays works, bad frames are named ValueErrors, and Georef maps world points to
cells and predictions back."""

import os

import numpy as np
import pytest
import strajnet

from conftest import RECORDS, SCENES

REAL = os.path.join(SCENES, "real", "motion_data_one_example.tfrecord.gz")
SCENARIO = os.path.join(SCENES, "scenario", "motion_data_one_scenario.tfrecord.gz")
CONVERTED = os.path.join(SCENES, "scenario", "converted.tfrecord.gz")


@pytest.fixture(scope="module")
def real_frame():
    (frame,) = list(strajnet.read_frames(REAL))
    return frame


def test_frame_layout(real_frame):
    f = real_frame
    n = f["agents/type"].shape[0]
    assert f["scenario_id"] == "a3bb37c25ce56418" and f["step"] == 10
    assert f["agents/x"].dtype == np.float64 and f["agents/x"].shape == (n, 11)
    assert f["agents/heading"].dtype == np.float32 and f["agents/valid"].dtype == np.bool_
    assert f["map/xyz"].shape == (f["map/type"].shape[0], 3) and f["map/xyz"].dtype == np.float64
    assert f["lights/state"].dtype == np.int64
    assert 0 <= f["ego"] < n and f["agents/valid"][f["ego"], 10]
    assert set(strajnet.FRAME_KEYS) <= set(f)


@pytest.mark.parametrize("path", [RECORDS, REAL, SCENARIO], ids=["synthetic", "real", "scenario"])
@pytest.mark.parametrize("preset", ["paper", "challenge"])
def test_record_frames_give_the_record_inputs(path, preset):
    frames = list(strajnet.read_frames(path))
    scenes = list(strajnet.read_scenes(path, preset))
    assert [f["scenario_id"] for f in frames] == [s["scenario_id"] for s in scenes]
    for f, s in zip(frames, scenes):
        got = strajnet.frame_inputs(f, preset)
        assert set(got) == set(strajnet.INPUT_NAMES)
        for name in strajnet.INPUT_NAMES:
            assert got[name].dtype == s[name].dtype, name
            np.testing.assert_array_equal(got[name], s[name], err_msg=name)


def test_scenario_and_converted_example_give_the_same_frame():
    (a,) = list(strajnet.read_frames(SCENARIO))
    (b,) = list(strajnet.read_frames(CONVERTED))
    assert set(a) == set(b)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


def test_a_frame_from_plain_lists_and_other_dtypes(real_frame):
    """A stack's own arrays: float32 positions, int validity, Python lists; no padding rows."""
    f = dict(real_frame)
    want = strajnet.frame_inputs(f)
    keep = np.flatnonzero(f["agents/valid"].any(axis=1))
    ego = int(np.flatnonzero(keep == f["ego"])[0])
    g = {k: (v[keep] if k.startswith("agents/") else v) for k, v in f.items()}
    g["ego"] = ego
    g["agents/valid"] = g["agents/valid"].astype(np.int32)
    g["agents/type"] = g["agents/type"].tolist()
    g["lights/state"] = g["lights/state"].astype(np.int8)
    got = strajnet.frame_inputs(g)
    # Agents without a valid state take no part (the real record has none: the same inputs).
    for name in strajnet.INPUT_NAMES:
        np.testing.assert_array_equal(got[name], want[name], err_msg=name)


def _bad(frame, key, value):
    g = dict(frame)
    if value is None:
        del g[key]
    else:
        g[key] = value
    with pytest.raises(ValueError) as e:
        strajnet.frame_inputs(g)
    return str(e.value)


def test_bad_frames_are_named_value_errors(real_frame):
    f = real_frame
    n, ego = f["agents/type"].shape[0], f["ego"]
    x = f["agents/x"].copy()
    x[ego, 10] = np.nan
    assert "frame `agents/x`" in _bad(f, "agents/x", x) and "NaN" in _bad(f, "agents/x", x)
    valid = f["agents/valid"].copy()
    valid[ego, 10] = False
    assert "frame `ego`" in _bad(f, "agents/valid", valid)
    assert "frame `ego`" in _bad(f, "ego", n)
    assert "frame `ego`" in _bad(f, "ego", -1)
    assert "frame `agents/vy`" in _bad(f, "agents/vy", f["agents/vy"][:, :10])
    assert "frame `agents/heading`" in _bad(f, "agents/heading", None)
    t = f["agents/type"].copy()
    t[0] = 7
    assert "frame `agents/type`" in _bad(f, "agents/type", t)
    m = f["map/type"].copy()
    m[3] = 99
    assert "frame `map/type`" in _bad(f, "map/type", m)
    assert "frame `map/xyz`" in _bad(f, "map/xyz", f["map/xyz"][:, :2])
    assert "frame `map/id`" in _bad(f, "map/id", f["map/id"][:-1])
    s = f["lights/state"].copy()
    s[0] = 12
    assert "frame `lights/state`" in _bad(f, "lights/state", s)
    assert "frame `agents/valid`" in _bad(f, "agents/valid", np.full((n, 11), 2))
    assert "frame `agents/x`" in _bad(f, "agents/x", np.array([["a"] * 11] * n))
    with pytest.raises(ValueError, match="preset"):
        strajnet.frame_inputs(f, "nope")


def test_replay_builds_each_frame_from_the_past_only():
    frames = list(strajnet.read_frames(REAL, replay=True))
    assert [f["step"] for f in frames] == list(range(10, 91))
    (current,) = list(strajnet.read_frames(REAL))
    for k in current:
        np.testing.assert_array_equal(frames[0][k], current[k], err_msg=k)
    # Frame at step s holds states s-10..s: its oldest state is the previous frame's second.
    a, b = frames[30], frames[31]
    np.testing.assert_array_equal(b["agents/x"][:, :10], a["agents/x"][:, 1:])
    np.testing.assert_array_equal(b["agents/valid"][:, :10], a["agents/valid"][:, 1:])


def test_georef_round_trips_and_follows_the_truth(real_frame, scenes_real):
    g = strajnet.Georef(real_frame)
    rng = np.random.default_rng(3)
    ego = real_frame["ego"]
    centre = np.array([real_frame["agents/x"][ego, 10], real_frame["agents/y"][ego, 10]])
    xy = centre + rng.uniform(-100, 100, (500, 2))
    for grid in ["input", "output"]:
        back = g.cell_to_world(g.world_to_cell(xy, grid), grid)
        assert np.abs(back - xy).max() < 1e-3
    rc = g.world_to_cell(centre[None], "output")
    np.testing.assert_allclose(rc, [[192.0, 128.0]], atol=1e-6)
    assert np.allclose(strajnet.Georef(real_frame, "challenge").world_to_cell(centre[None], "input"), [[320.0, 256.0]])
    with pytest.raises(ValueError, match="grid"):
        g.world_to_cell(xy, "sideways")
    # Truth as the predictions: occupancy 1 on occupied cell centres, 0 far away.
    truth = scenes_real
    logits = np.full((1, 256, 256, 32), -30.0, dtype=np.float32)
    for k in range(8):
        logits[0, ..., 4 * k] = np.where(truth["truth.observed_occupancy"][0, k] > 0, 30.0, -30.0)
    out = {"output.logits": logits}
    rows, cols = np.nonzero(truth["truth.observed_occupancy"][0, 0])
    pts = g.cell_to_world(np.stack([rows, cols], axis=1).astype(np.float64), "output")
    occ = g.occupancy_at(out, 0, pts)
    assert occ["observed"].shape == (len(rows),) and occ["observed"].min() > 0.999
    assert occ["occluded"].max() < 1e-6
    far = g.occupancy_at(out, 0, centre[None] + 1000.0)
    assert far["observed"][0] == 0.0
    with pytest.raises(ValueError, match="waypoint"):
        g.occupancy_at(out, 8, pts)
    flow = g.flow_at(out, 0, pts[:3])
    assert flow.shape == (3, 2)


@pytest.fixture(scope="module")
def scenes_real():
    (s,) = list(strajnet.read_scenes(REAL))
    return s
