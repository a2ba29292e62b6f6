"""write_submission / SubmissionWriter against the golden shard written with Waymo's own protos."""

import gzip
import json
import os
import tarfile

import numpy as np
import pytest
import strajnet

from conftest import GOLDEN, golden, unpack_submission

HEADER = dict(
    account_name="someone@example.com",
    method_name="strajnet-golden",
    authors=["A. Author", "B. Author"],
    affiliation="Example Lab",
    description="golden submission for tests",
    method_link="https://example.com/strajnet",
    num_model_parameters="12.5M",
)


def golden_predictions():
    t, meta = golden("submission/predictions.safetensors.gz")
    return dict(t), json.loads(meta["scenario_ids"])


def test_shard_equals_the_official_one(tmp_path):
    pred, ids = golden_predictions()
    path = strajnet.write_submission(pred, ids, tmp_path, **HEADER)
    assert os.path.basename(path) == "occupancy_flow_submission.binproto-00000-of-00150"
    ours_header, ours = unpack_submission(open(path, "rb").read())
    ref_header, ref = unpack_submission(
        gzip.open(os.path.join(GOLDEN, "submission", "occupancy_flow_submission.binproto-00000-of-00150.gz")).read()
    )
    assert ours_header == ref_header
    assert ours_header["flags"] == (0, 0, 0)
    assert list(ours) == list(ref) == ids
    for sid in ids:
        for a, b in zip(ours[sid], ref[sid]):
            np.testing.assert_array_equal(a, b)


def test_writer_batches_shards_and_pack(tmp_path):
    pred, ids = golden_predictions()
    one = lambda b: {k: v[b : b + 1] for k, v in pred.items()}  # noqa: E731
    header = dict(HEADER)
    header.pop("num_model_parameters")
    with strajnet.SubmissionWriter(tmp_path / "sub", shard=7, preset="challenge", **header) as w:
        w.add(ids[0], one(0))
        w.add([ids[1]], one(1))
        assert len(w) == 2
    shard = tmp_path / "sub" / "occupancy_flow_submission.binproto-00007-of-00150"
    h, scenes = unpack_submission(shard.read_bytes())
    assert h["num_model_parameters"] == "12.5M" and list(scenes) == ids
    names = strajnet.pack_submission(tmp_path / "sub", tmp_path / "submission.tar.gz")
    assert names == [shard.name]
    with tarfile.open(tmp_path / "submission.tar.gz", "r:gz") as tar:
        assert tar.getnames() == [shard.name]


def test_submission_errors(tmp_path):
    pred, ids = golden_predictions()
    with pytest.raises(ValueError, match="num_model_parameters"):
        strajnet.write_submission(pred, ids, tmp_path, account_name="a", method_name="m")
    with pytest.raises(ValueError, match="1 scenario id"):
        strajnet.write_submission(pred, ids[:1], tmp_path, **HEADER)
    with pytest.raises(ValueError, match="shard 150"):
        strajnet.write_submission(pred, ids, tmp_path, shard=150, **HEADER)
    with pytest.raises(ValueError, match="account_name"):
        strajnet.write_submission(pred, ids, tmp_path, **dict(HEADER, account_name=" "))
    with pytest.raises(ValueError, match="appears twice"):
        strajnet.write_submission(pred, [ids[0], ids[0]], tmp_path, **HEADER)
    bad = dict(pred, **{"output.observed_occupancy": pred["output.observed_occupancy"] * 2})
    with pytest.raises(ValueError, match="output.observed_occupancy"):
        strajnet.write_submission(bad, ids, tmp_path, **HEADER)
    w = strajnet.SubmissionWriter(tmp_path / "x", **HEADER)
    w.finish()
    with pytest.raises(ValueError, match="finished"):
        w.add(ids, pred)
