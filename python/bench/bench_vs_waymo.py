#!/usr/bin/env python3
"""strajnet's Python package against the code occupancy-flow users run today, per scene, on the
same inputs, in one run on one machine. Not a test (it needs TensorFlow); see docs/python.md.

Two comparisons, each side timed per scene, taking turns scene by scene so that a slow spell of
a shared machine hits both:

* **metrics**: ``strajnet.metrics(pred, scene)`` against Waymo's
  ``occupancy_flow_metrics.compute_occupancy_flow_metrics(config, true_waypoints, pred_waypoints)``
  (the same predictions: the strajnet engine's outputs, computed once, untimed). The seven values
  and the three counts are compared.
* **scenes**: ``strajnet.read_scenes(records)`` (inputs and truth of every record) against
  (a) Waymo's grids, ``parse_tf_example`` + ``add_sdc_fields`` +
  ``occupancy_flow_grids.create_ground_truth_timestep_grids`` +
  ``create_ground_truth_waypoint_grids`` (the truth), and (b) the STrajNet authors'
  preprocessing of one record (``data_preprocessing.Processor``: their 512-cell Waymo grids,
  actors, centre lines, matplotlib map raster, flow, truth), without the TFRecord writing. Our
  truth is compared with (a) cell for cell; our inputs with (b) (ogm, vec_flow, actors,
  occl_actors exactly, the map raster by the fraction of equal pixels).

Run with a Python that has TensorFlow 2.12, waymo-open-dataset-tf-2-12-0 (1.6.4),
tensorflow-graphics, tensorflow-addons, matplotlib and strajnet, e.g.::

    ~/.cache/tf212/bin/python python/bench/bench_vs_waymo.py --strajnet-src ~/.cache/strajnet-src

``--records`` defaults to the golden records (tests/golden/scenes/womd-synth.tfrecord.gz,
decompressed to a temporary file so that both sides read a plain TFRecord).
"""

from __future__ import annotations

import argparse
import gzip
import os
import shutil
import statistics
import sys
import tempfile
import time

os.environ.setdefault("CUDA_VISIBLE_DEVICES", "-1")
os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")

import numpy as np  # noqa: E402

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
CONFIG_256 = """
num_past_steps: 10
num_future_steps: 80
num_waypoints: 8
cumulative_waypoints: false
normalize_sdc_yaw: true
grid_height_cells: 256
grid_width_cells: 256
sdc_y_in_grid: 192
sdc_x_in_grid: 128
pixels_per_meter: 3.2
agent_points_per_side_length: 48
agent_points_per_side_width: 16
"""


def parse_args():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--records", help="a plain or gzip TFRecord of WOMD tf.Examples (default: the golden records)")
    p.add_argument("--strajnet-src", help="the authors' code (the folder holding data_preprocessing.py); without it (b) is skipped")
    p.add_argument("--rounds", type=int, default=3, help="timed passes over the records (after one warm-up pass)")
    p.add_argument("--skip", default="", help="comma-separated parts to skip: metrics, grids, authors")
    return p.parse_args()


def plain_records(path: str | None) -> tuple[str, str | None]:
    """A plain TFRecord path (TensorFlow would need compression_type for gzip), and a temp dir."""
    path = path or os.path.join(REPO, "tests/golden/scenes/womd-synth.tfrecord.gz")
    with open(path, "rb") as f:
        gz = f.read(2) == b"\x1f\x8b"
    if not gz:
        return path, None
    tmp = tempfile.mkdtemp(prefix="strajnet-bench-")
    out = os.path.join(tmp, "records.tfrecord")
    with gzip.open(path, "rb") as src, open(out, "wb") as dst:
        shutil.copyfileobj(src, dst)
    return out, tmp


def median_ms(ts):
    return 1e3 * statistics.median(ts)


def span(ts):
    return f"median {median_ms(ts):8.1f} ms  (min {1e3 * min(ts):.1f}, max {1e3 * max(ts):.1f}, n={len(ts)})"


def main():
    args = parse_args()
    skip = set(filter(None, args.skip.split(",")))
    import strajnet
    import tensorflow as tf
    from google.protobuf import text_format
    from waymo_open_dataset.protos import occupancy_flow_metrics_pb2
    from waymo_open_dataset.utils import occupancy_flow_data, occupancy_flow_grids, occupancy_flow_metrics

    config = occupancy_flow_metrics_pb2.OccupancyFlowTaskConfig()
    text_format.Parse(CONFIG_256, config)
    records, tmp = plain_records(args.records)
    raw = [r.numpy() for r in tf.data.TFRecordDataset(records)]
    n = len(raw)
    print(f"{n} record(s) from {records}; tensorflow {tf.__version__}, strajnet {strajnet.__version__}, "
          f"{os.cpu_count()} CPU(s), load average {os.getloadavg()[0]:.1f}")

    def waymo_parse(example: bytes):
        inputs = occupancy_flow_data.parse_tf_example(tf.constant(example))
        inputs = {k: v[tf.newaxis] for k, v in inputs.items()}
        return occupancy_flow_data.add_sdc_fields(inputs)

    def waymo_truth(example: bytes):
        inputs = waymo_parse(example)
        timestep = occupancy_flow_grids.create_ground_truth_timestep_grids(inputs, config)
        return occupancy_flow_grids.create_ground_truth_waypoint_grids(timestep, config)

    # ---- scenes ----------------------------------------------------------------------------
    def ours_scenes():
        t0 = time.perf_counter()
        scenes = list(strajnet.read_scenes(records))
        return scenes, (time.perf_counter() - t0) / len(scenes)

    def ours_grids():
        t0 = time.perf_counter()
        grids = list(strajnet.waypoint_grids(records))
        return grids, (time.perf_counter() - t0) / len(grids)

    scenes, _ = ours_scenes()  # warm-up
    grids = [waymo_truth(r) for r in raw]  # warm-up, and the truth for the metrics
    ours_t, ours_g, waymo_t, authors_t = [], [], [], []
    processor = None
    if args.strajnet_src and "authors" not in skip:
        processor = authors_processor(args.strajnet_src, config)
        authors_check = [authors_scene(processor, waymo_parse, r) for r in raw]  # warm-up
    for _ in range(args.rounds):
        scenes, per_scene = ours_scenes()
        ours_t.extend([per_scene] * n)
        truth_only, per_scene = ours_grids()
        ours_g.extend([per_scene] * n)
        for r in raw:
            if "grids" not in skip:
                t0 = time.perf_counter()
                waymo_truth(r)
                waymo_t.append(time.perf_counter() - t0)
            if processor is not None:
                t0 = time.perf_counter()
                authors_scene(processor, waymo_parse, r)
                authors_t.append(time.perf_counter() - t0)

    # Equality of the truth with Waymo's grids, cell for cell (read_scenes and waypoint_grids).
    worst = 0
    for s, t in zip(scenes, truth_only):
        for name in ["truth.observed_occupancy", "truth.occluded_occupancy", "truth.flow_origin_occupancy", "truth.flow"]:
            worst = max(worst, int(np.count_nonzero(s[name] != t[name])))
    for s, g in zip(scenes, grids):
        v = g.vehicles
        for ours, theirs in [
            (s["truth.observed_occupancy"], v.observed_occupancy),
            (s["truth.occluded_occupancy"], v.occluded_occupancy),
            (s["truth.flow_origin_occupancy"], v.flow_origin_occupancy),
        ]:
            theirs = np.stack([t.numpy()[0, :, :, 0] for t in theirs])
            worst = max(worst, int(np.count_nonzero(ours[0] != (theirs != 0))))
        flow = np.stack([t.numpy()[0] for t in v.flow])
        worst = max(worst, int(np.count_nonzero(s["truth.flow"][0] != flow)))
    print("\nscenes (per scene)")
    print(f"  strajnet.read_scenes (inputs + truth)   {span(ours_t)}")
    print(f"  strajnet.waypoint_grids (truth only)    {span(ours_g)}")
    if waymo_t:
        print(f"  Waymo's grids (truth only)              {span(waymo_t)}")
        print(f"  -> read_scenes is {statistics.median(waymo_t) / statistics.median(ours_t):.1f}x faster than Waymo's grids, "
              f"waypoint_grids {statistics.median(waymo_t) / statistics.median(ours_g):.1f}x")
    if authors_t:
        print(f"  authors' preprocessing (inputs + truth) {span(authors_t)}")
        print(f"  -> read_scenes is {statistics.median(authors_t) / statistics.median(ours_t):.1f}x faster than the authors' preprocessing")
    print(f"  truth (both) vs Waymo's grids: {worst} differing cells/values (worst tensor of {n} scene(s))")
    if processor is not None:
        compare_inputs(scenes, authors_check)

    # ---- metrics ---------------------------------------------------------------------------
    if "metrics" in skip:
        return
    engine = strajnet.Engine(backend="cpu")
    preds = [engine.run(s) for s in scenes]
    pred_grids = [waymo_prediction(occupancy_flow_grids, tf, p) for p in preds]
    for s, p, g, pg in zip(scenes, preds, grids, pred_grids):  # warm-up
        strajnet.metrics(p, s)
        occupancy_flow_metrics.compute_occupancy_flow_metrics(config, g, pg)
    ours_m, waymo_m, diffs = [], [], []
    for _ in range(args.rounds):
        for s, p, g, pg in zip(scenes, preds, grids, pred_grids):
            t0 = time.perf_counter()
            m = strajnet.metrics(p, s)
            ours_m.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            w = occupancy_flow_metrics.compute_occupancy_flow_metrics(config, g, pg)
            waymo_m.append(time.perf_counter() - t0)
            for name in strajnet.METRIC_NAMES:
                diffs.append((abs(m[name] - getattr(w, name)), name))
            for name in ["num_waypoints_with_observed_occupancy", "num_waypoints_with_occluded_occupancy", "num_waypoints_with_flow"]:
                if m[name] != getattr(w, name):
                    diffs.append((float("inf"), name))
    worst_diff, worst_name = max(diffs)
    print("\nmetrics (per scene)")
    print(f"  strajnet.metrics                        {span(ours_m)}")
    print(f"  Waymo's compute_occupancy_flow_metrics  {span(waymo_m)}")
    print(f"  -> strajnet.metrics is {statistics.median(waymo_m) / statistics.median(ours_m):.1f}x faster")
    print(f"  values: max abs difference {worst_diff:.2e} ({worst_name}); counts equal: {worst_diff != float('inf')}")
    if tmp:
        shutil.rmtree(tmp, ignore_errors=True)


def waymo_prediction(occupancy_flow_grids, tf, p):
    """Our prediction as Waymo's WaypointGrids (lists of [1,256,256,C] tensors)."""
    pred = occupancy_flow_grids.WaypointGrids()
    obs, occ, flow = p["output.observed_occupancy"][0], p["output.occluded_occupancy"][0], p["output.flow"][0]
    pred.vehicles.observed_occupancy = [tf.constant(obs[k][None, :, :, None]) for k in range(8)]
    pred.vehicles.occluded_occupancy = [tf.constant(occ[k][None, :, :, None]) for k in range(8)]
    pred.vehicles.flow = [tf.constant(flow[k][None]) for k in range(8)]
    return pred


def authors_processor(src: str, config):
    """The authors' Processor, imported from their code (matplotlib 3.10 lacks
    FigureCanvasAgg.tostring_rgb, which image_process calls: it is given back as the same RGB
    bytes, as the golden data's generator does)."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    if not hasattr(FigureCanvasAgg, "tostring_rgb"):
        FigureCanvasAgg.tostring_rgb = lambda self: np.asarray(self.buffer_rgba())[..., :3].tobytes()
    sys.path.insert(0, os.path.abspath(os.path.expanduser(src)))
    import data_preprocessing

    return data_preprocessing.Processor(rasterisation_size=256, area_size=[70, 35, 50], max_occu=16, max_actors=48, radius=30)


def authors_scene(processor, waymo_parse, example: bytes):
    """The body of the authors' `Processor.workflow` for one record, without the writing."""
    import data_preprocessing

    frame = waymo_parse(example)
    frame = data_preprocessing.add_sdc_fields(frame)
    processor.read_data(frame)
    ogm, timestep_grids = processor.ogm_process(frame)
    actors, occl_actors = processor.actor_traj_process()
    processor.map_traj_process()
    image = processor.image_process(show_image=False)
    vec_flow, _ = processor.flow_process(timestep_grids)
    gt_obs, gt_occ, gt_flow, gt_origin = processor.gt_process(timestep_grids)
    return dict(ogm=ogm, actors=actors, occl_actors=occl_actors, image=image, vec_flow=vec_flow, gt_obs=gt_obs)


def compare_inputs(scenes, authors):
    """Our paper inputs against the centre crop of the authors' 512-cell ones."""
    c = slice(128, 384)
    bad = {"ogm": 0, "vec_flow": 0, "actors": 0, "occl_actors": 0, "truth vs gt": 0}
    agree = []
    for s, a in zip(scenes, authors):
        bad["ogm"] += int(np.count_nonzero(s["input.ogm"][0] != a["ogm"][c, c].astype(np.uint8)))
        bad["vec_flow"] += int(np.count_nonzero(s["input.vec_flow"][0] != a["vec_flow"][c, c]))
        bad["actors"] += int(np.count_nonzero(s["input.actors"][0] != a["actors"].astype(np.float32)))
        bad["occl_actors"] += int(np.count_nonzero(s["input.occl_actors"][0] != a["occl_actors"].astype(np.float32)))
        bad["truth vs gt"] += int(np.count_nonzero(s["truth.observed_occupancy"][0] != a["gt_obs"][:, c, c, 0]))
        agree.append(float(np.mean(np.all(s["scene.map_rgb"][0] == a["image"], axis=-1))))
    print("  inputs vs the authors' (centre crop of their 512 grid): "
          + ", ".join(f"{k} {v} differing" for k, v in bad.items())
          + f"; map raster: {100 * min(agree):.2f}-{100 * max(agree):.2f} % of pixels equal")


if __name__ == "__main__":
    main()
