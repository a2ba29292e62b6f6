"""strajnet.metrics and strajnet.Aggregate against the official values (tests/golden/scenes/
metrics.json: Waymo's compute_occupancy_flow_metrics on the golden scenes)."""

import json
import os
import pickle

import numpy as np
import pytest
import strajnet

from conftest import SCENES, golden

TOL = 1e-5  # as tests/metrics.rs
EXPECTED = json.load(open(os.path.join(SCENES, "metrics.json")))["records"]


def prediction(obs, occ, flow):
    return {
        "output.observed_occupancy": np.ascontiguousarray(obs, np.float32),
        "output.occluded_occupancy": np.ascontiguousarray(occ, np.float32),
        "output.flow": np.ascontiguousarray(flow, np.float32),
    }


def cases(scenes):
    """(label, record, prediction, expected) for the 11 golden cases."""
    out = []
    for i, s in enumerate(scenes):
        want = EXPECTED[str(i)]
        if "random" in want:
            t, _ = golden(f"scenes/metrics-{i}.safetensors.gz")
            p = prediction(t["pred/observed_occupancy"][None, ..., 0], t["pred/occluded_occupancy"][None, ..., 0], t["pred/flow"][None])
            out.append((f"record {i} random", i, p, want["random"]))
        obs, occ = s["truth.observed_occupancy"], s["truth.occluded_occupancy"]
        zeros = np.zeros(obs.shape, np.float32)
        out.append((f"record {i} truth", i, prediction(obs, occ, s["truth.flow"]), want["truth"]))
        out.append((f"record {i} all_zero", i, prediction(zeros, zeros, np.zeros(s["truth.flow"].shape)), want["all_zero"]))
        halves = np.full(obs.shape, 0.5, np.float32)
        out.append((f"record {i} zero_logits", i, prediction(halves, halves, np.zeros(s["truth.flow"].shape)), want["zero_logits"]))
    return out


def check(label, got, want):
    for name in strajnet.METRIC_NAMES:
        assert abs(got[name] - want[name]) <= TOL, (label, name, got[name], want[name])
        short = name[len("vehicles_"):]
        for k, (g, w) in enumerate(zip(got["per_waypoint"][short], want["per_waypoint"][short])):
            assert (g is None) == (w is None), (label, name, k)
            if w is not None:
                assert abs(g - w) <= TOL, (label, name, k, g, w)
    for name in ["num_waypoints_with_observed_occupancy", "num_waypoints_with_occluded_occupancy", "num_waypoints_with_flow"]:
        assert got[name] == want[name], (label, name)
    assert got["scenes"] == 1


def test_the_eleven_golden_cases(scenes):
    all_cases = cases(scenes)
    assert len(all_cases) == 11
    for label, i, pred, want in all_cases:
        check(label, strajnet.metrics(pred, scenes[i]), want)


def test_a_batch_is_the_mean_over_its_scenes(scenes):
    all_cases = cases(scenes)
    pred = {k: np.concatenate([c[2][k] for c in all_cases]) for k in all_cases[0][2]}
    truth = {k: np.concatenate([scenes[c[1]][k] for c in all_cases]) for k in strajnet.TRUTH_NAMES}
    got = strajnet.metrics(pred, truth)
    assert got["scenes"] == 11
    for name in strajnet.METRIC_NAMES:
        mean = np.mean([c[3][name] for c in all_cases])
        assert abs(got[name] - mean) <= TOL, name
    assert got["num_waypoints_with_flow"] == 88


def test_every_input_layout_gives_the_same_digits(scenes):
    """The in-place path (float32 / uint8, C order) and the library's readers (any other dtype
    or layout) agree exactly; logits alone equal the probabilities derived from them."""
    label, i, pred, _ = cases(scenes)[0]
    truth = scenes[i]
    base = strajnet.metrics(pred, truth)
    as_bool = {k: (truth[k].astype(bool) if truth[k].dtype == np.uint8 else truth[k]) for k in strajnet.TRUTH_NAMES}
    as_f32 = {k: (v.astype(np.float32) if k in strajnet.TRUTH_NAMES else v) for k, v in truth.items()}
    fortran = {k: np.asfortranarray(v) for k, v in pred.items()}
    as_f64 = {k: v.astype(np.float64) for k, v in pred.items()}
    for other_pred, other_truth in [(pred, as_bool), (pred, as_f32), (fortran, truth), (as_f64, truth)]:
        assert strajnet.metrics(other_pred, other_truth) == base
    # output.logits alone, as an engine's output without the derived tensors.
    rng = np.random.default_rng(5)
    logits = rng.normal(-2, 3, (1, 256, 256, 32)).astype(np.float32)
    obs = 1 / (1 + np.exp(-logits[..., 0::4].astype(np.float64).transpose(0, 3, 1, 2)))
    via_logits = strajnet.metrics({"output.logits": logits}, truth)
    np.testing.assert_allclose(
        via_logits["vehicles_observed_iou"],
        strajnet.metrics(dict(pred, **{"output.observed_occupancy": obs.astype(np.float32)}), truth)["vehicles_observed_iou"],
        atol=1e-6,
    )


def test_aggregate_sums_are_exact_in_any_order(scenes):
    all_cases = cases(scenes)
    whole = strajnet.Aggregate()
    for _, i, p, _ in all_cases:
        whole.add(p, scenes[i])
    assert whole.scenes == 11
    # Reverse order, in three parts merged in another grouping, through JSON and pickle.
    parts = [strajnet.Aggregate() for _ in range(3)]
    for n, (_, i, p, _) in enumerate(reversed(all_cases)):
        parts[n % 3].add(p, scenes[i])
    merged = strajnet.Aggregate().merge(pickle.loads(pickle.dumps(parts[2])))
    merged.merge(strajnet.Aggregate.from_json(parts[0].to_json())).merge(parts[1])
    assert merged == whole
    assert merged.summary() == whole.summary()
    batch = strajnet.metrics(
        {k: np.concatenate([c[2][k] for c in all_cases]) for k in all_cases[0][2]},
        {k: np.concatenate([scenes[c[1]][k] for c in all_cases]) for k in strajnet.TRUTH_NAMES},
    )
    assert batch == whole.summary()
    # A part file of `strajnet eval --shard` holds the same JSON under "aggregate".
    part = json.dumps({"format": "strajnet-eval-part/1", "shard": 0, "shards": 1, "aggregate": json.loads(whole.to_json())})
    assert strajnet.Aggregate.from_json(part) == whole
    with pytest.raises(ValueError, match="aggregate"):
        strajnet.Aggregate.from_json('{"scenes": 1}')
    with pytest.raises(TypeError):
        whole.merge({"scenes": 1})
    empty = strajnet.Aggregate().summary()
    assert empty["scenes"] == 0 and empty["per_waypoint"]["observed_auc"] == [None] * 8


def test_metrics_release_the_gil(scenes):
    import threading
    import time

    label, i, pred, _ = cases(scenes)[0]
    big = {k: np.concatenate([v] * 12) for k, v in pred.items()}
    truth = {k: np.concatenate([scenes[i][k]] * 12) for k in strajnet.TRUTH_NAMES}
    done, ticks = threading.Event(), [0]
    t = threading.Thread(target=lambda: (strajnet.metrics(big, truth), done.set()))
    start = time.perf_counter()
    t.start()
    while not done.is_set():
        ticks[0] += 1
        time.sleep(0.001)
    t.join()
    elapsed = time.perf_counter() - start
    assert elapsed < 0.05 or ticks[0] > 10, (elapsed, ticks)
