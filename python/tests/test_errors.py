"""Bad inputs raise the right Python exceptions, naming the tensor, file or record; nothing
crashes the interpreter."""

import gzip
import os
import shutil

import numpy as np
import pytest
import strajnet

from conftest import RECORDS, SCENES, case_inputs, golden


@pytest.fixture(scope="module")
def inputs():
    return {k: np.array(v) for k, v in case_inputs(2).items()}


def with_(d, **changes):
    out = dict(d)
    for k, v in changes.items():
        name = k.replace("__", ".")
        if v is None:
            out.pop(name)
        else:
            out[name] = v
    return out


@pytest.mark.parametrize(
    "change, name, words",
    [
        ({"input__ogm": None}, "input.ogm", "missing"),
        ({"input__map_image": None}, "input.map_image", "missing"),
        ({"input__ogm": np.zeros((1, 256, 256, 11, 2), np.int64)}, "input.ogm", "dtype"),
        ({"input__actors": np.zeros((1, 48, 11, 8), np.int32)}, "input.actors", "dtype"),
        ({"input__ogm": np.zeros((1, 256, 256, 10, 2), np.uint8)}, "input.ogm", "shape"),
        ({"input__ogm": np.zeros((1, 300, 300, 11, 2), np.uint8)}, "input.ogm", "preset"),
        ({"input__ogm": np.zeros((0, 256, 256, 11, 2), np.uint8)}, "input.ogm", "batch size 0"),
        ({"input__vec_flow": np.zeros((1, 128, 128, 2), np.float32)}, "input.vec_flow", "shape"),
        ({"input__actors": np.zeros((2, 48, 11, 8), np.float32)}, "input.actors", "batch size 2"),
        ({"input__occl_actors": np.full((1, 16, 11, 8), np.nan, np.float32)}, "input.occl_actors", "non-finite"),
        ({"input__map_image": "not an array"}, "input.map_image", ""),
        ({"input__actors": np.zeros((1, 48, 11, 8), np.complex64)}, "input.actors", "dtype"),
    ],
)
def test_engine_input_errors_name_the_tensor(engine1, inputs, change, name, words):
    with pytest.raises(ValueError) as e:
        engine1.run(with_(inputs, **change))
    assert f"`{name}`" in str(e.value) and words in str(e.value), str(e.value)


def test_grid_of_the_other_preset(engine1):
    ch = case_inputs(3)  # challenge, 512 grid
    with pytest.raises(ValueError, match="input.ogm.*preset `paper`"):
        engine1.run(ch)


def test_engine_options():
    with pytest.raises(ValueError, match="f16"):
        strajnet.Engine(precision="f16", backend="cpu")
    with pytest.raises(ValueError, match="backend `tpu`"):
        strajnet.Engine(backend="tpu")
    with pytest.raises(ValueError, match="preset `huge`"):
        strajnet.Engine(preset="huge")
    with pytest.raises(ValueError, match="seed"):
        strajnet.Engine(seed=-1)
    with pytest.raises(TypeError):
        strajnet.Engine(backend="cpu").run([1, 2, 3])


def test_weights_file_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="nope.safetensors"):
        strajnet.Engine(weights=tmp_path / "nope.safetensors")
    junk = tmp_path / "junk.safetensors"
    junk.write_bytes(b"this is not a safetensors file")
    with pytest.raises(OSError, match="junk.safetensors"):
        strajnet.Engine(weights=junk)
    few = tmp_path / "few.safetensors"
    strajnet.save(few, {"encoder.embed_norm.gamma": np.ones(7, np.float32)})
    with pytest.raises(ValueError, match="problem"):
        strajnet.Engine(weights=few, preset="paper")


def gunzipped(tmp_path, name):
    src = os.path.join(SCENES, "bad", name + ".gz")
    dst = tmp_path / name
    with gzip.open(src) as f, open(dst, "wb") as g:
        shutil.copyfileobj(f, g)
    return dst


@pytest.mark.parametrize(
    "name, exc, words",
    [
        ("truncated.tfrecord", OSError, "truncated payload"),
        ("badcrc.tfrecord", OSError, "CRC32C"),
        ("not-a-tfrecord.bin", OSError, "not a TFRecord file"),
        ("missing-feature.tfrecord", ValueError, "feature `state/past/x`: missing"),
        ("wrong-length.tfrecord", ValueError, "feature `state/current/y`: has 127 values"),
    ],
)
def test_bad_records(tmp_path, name, exc, words):
    path = gunzipped(tmp_path, name)
    for reader in (strajnet.read_scenes, strajnet.waypoint_grids):
        with pytest.raises(exc) as e:
            list(reader(path))
        assert words in str(e.value) and name in str(e.value), str(e.value)
        assert not (exc is ValueError and isinstance(e.value, OSError))


def test_records_before_a_bad_one_are_yielded(tmp_path):
    both = tmp_path / "good-then-bad.tfrecord"
    with open(both, "wb") as f:
        f.write(gzip.open(RECORDS).read())
        f.write(gzip.open(os.path.join(SCENES, "bad", "badcrc.tfrecord.gz")).read())
    it = strajnet.read_scenes(both)
    got = [next(it)["scenario_id"] for _ in range(3)]
    assert got == ["0248922f6360c618", "3d63edc20a45a9d5", "17947e2ff5815a06"]
    with pytest.raises(OSError, match="record 3"):
        next(it)
    assert list(it) == []  # the stream ended with the error


def test_missing_files_and_options(tmp_path):
    with pytest.raises(FileNotFoundError, match="no-such.tfrecord"):
        list(strajnet.read_scenes(tmp_path / "no-such.tfrecord"))
    with pytest.raises(FileNotFoundError):
        strajnet.count_records([RECORDS, tmp_path / "no-such.tfrecord"])
    with pytest.raises(ValueError, match="preset"):
        strajnet.read_scenes(RECORDS, preset="big")
    with pytest.raises(ValueError, match="agent_type"):
        strajnet.waypoint_grids(RECORDS, agent_type="trucks")
    with pytest.raises(ValueError, match="shard"):
        strajnet.read_scenes(RECORDS, shard=(2, 2))
    with pytest.raises(ValueError, match="no TFRecord"):
        strajnet.read_scenes([])
    with pytest.raises(FileNotFoundError):
        strajnet.load(tmp_path / "none.safetensors")


@pytest.fixture(scope="module")
def pred_truth():
    t, _ = golden("scenes/metrics-0.safetensors.gz")
    pred = {
        "output.observed_occupancy": np.ascontiguousarray(t["pred/observed_occupancy"][None, ..., 0]),
        "output.occluded_occupancy": np.ascontiguousarray(t["pred/occluded_occupancy"][None, ..., 0]),
        "output.flow": np.ascontiguousarray(t["pred/flow"][None]),
    }
    return pred


@pytest.mark.parametrize(
    "which, name, value, words",
    [
        ("pred", "output.observed_occupancy", 1.5, "not a probability"),
        ("pred", "output.occluded_occupancy", -0.25, "not a probability"),
        ("pred", "output.flow", np.nan, "non-finite"),
        ("truth", "truth.observed_occupancy", 2, "not 0 or 1"),
        ("truth", "truth.flow_origin_occupancy", 7, "not 0 or 1"),
        ("truth", "truth.flow", np.inf, "non-finite"),
    ],
)
def test_metric_value_errors_name_the_tensor(scenes, pred_truth, which, name, value, words):
    pred, truth = dict(pred_truth), dict(scenes[0])
    d = pred if which == "pred" else truth
    a = d[name].copy()
    a.reshape(-1)[12345] = value
    d[name] = a
    with pytest.raises(ValueError) as e:
        strajnet.metrics(pred, truth)
    assert f"`{name}`" in str(e.value) and words in str(e.value), str(e.value)
    # An aggregate is left as it was.
    agg = strajnet.Aggregate()
    with pytest.raises(ValueError):
        agg.add(pred, truth)
    assert agg.scenes == 0


def test_metric_shape_errors(scenes, pred_truth):
    truth = scenes[0]
    bad = dict(pred_truth, **{"output.flow": pred_truth["output.flow"][..., :1]})
    with pytest.raises(ValueError, match="`output.flow`.*shape"):
        strajnet.metrics(bad, truth)
    two = {k: np.concatenate([v, v]) for k, v in pred_truth.items()}
    with pytest.raises(ValueError, match="batch size 1 differs from the prediction's 2"):
        strajnet.metrics(two, truth)
    missing = dict(truth)
    missing.pop("truth.flow")
    with pytest.raises(ValueError, match="`truth.flow`.*missing"):
        strajnet.metrics(pred_truth, missing)
    with pytest.raises(ValueError, match="`output.observed_occupancy`.*missing"):
        strajnet.metrics({}, truth)
    with pytest.raises(TypeError):
        strajnet.metrics(pred_truth, None)
