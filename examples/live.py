#!/usr/bin/env python3
"""A live replay in Python: a recorded WOMD scenario fed to the engine the way a driving stack
would feed it, one frame per 100 ms (the same as examples/live.rs).

For every step of the recording that has 10 past steps (81 frames for a 91-step record) the
frame holds the agents' states up to that step and nothing later (``read_frames(replay=True)``).
Each frame goes through three stages, timed separately: frame -> inputs
(``strajnet.frame_inputs``, which validates the frame), the model (``Engine.run``) and the
read-back (``Georef.occupancy_at`` on a 60 m x 60 m lattice around the ego, every waypoint). It
prints each stage's p50 / p99 / max and the process's resident memory.

    python examples/live.py                                  # the real WOMD test record
    python examples/live.py RECORDS.tfrecord --backend gpu --frames 20
"""

import argparse
import os
import sys
import time

import numpy as np
import strajnet

HERE = os.path.dirname(os.path.abspath(__file__))
DEFAULT = os.path.join(HERE, "..", "tests", "golden", "scenes", "real", "motion_data_one_example.tfrecord.gz")


def rss_mib() -> float:
    """Resident set size of this process (Linux; 0 elsewhere)."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
    except OSError:
        return 0.0


def percentiles(ms) -> str:
    v = np.sort(np.asarray(ms))
    at = lambda q: v[int(round((len(v) - 1) * q))]  # noqa: E731
    return f"p50 {at(0.5):7.2f}  p99 {at(0.99):7.2f}  max {v[-1]:7.2f} ms"


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("records", nargs="?", default=DEFAULT, help="TFRecord file of WOMD tf.Example or Scenario records")
    p.add_argument("--index", type=int, default=0, help="the record to replay (0-based)")
    p.add_argument("--weights", help="weights file (default: the deterministic weights of --seed)")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--preset", default="paper", choices=["paper", "challenge"])
    p.add_argument("--backend", default="cpu", choices=["cpu", "gpu", "auto"])
    p.add_argument("--frames", type=int, help="replay only the first N frames")
    args = p.parse_args()

    engine = strajnet.Engine(args.weights, preset=args.preset, seed=args.seed, backend=args.backend)
    frames = strajnet.read_frames(args.records, replay=True)
    build, run, read, rss, skipped = [], [], [], [], 0
    record, first_id = -1, None
    lattice = np.stack(np.meshgrid(np.arange(-30, 31), np.arange(-30, 31)), axis=-1).reshape(-1, 2).astype(np.float64)
    for frame in frames:
        if frame["step"] == 10:
            record += 1
        if record < args.index:
            continue
        if record > args.index or (args.frames is not None and len(build) + skipped >= args.frames):
            break
        if first_id is None:
            first_id = frame["scenario_id"]
            print(f"replaying `{first_id}` ({len(frame['agents/type'])} agents, {len(frame['map/type'])} map points), "
                  f"preset {engine.preset}, {engine.device}")
        t0 = time.perf_counter()
        try:
            inputs = strajnet.frame_inputs(frame, args.preset)
        except ValueError as e:  # the ego is not valid at every step of every record
            print(f"step {frame['step']}: {e}", file=sys.stderr)
            skipped += 1
            continue
        t1 = time.perf_counter()
        out = engine.run(inputs)
        t2 = time.perf_counter()
        georef = strajnet.Georef(frame, args.preset)
        ego = frame["ego"]
        points = lattice + [frame["agents/x"][ego, 10], frame["agents/y"][ego, 10]]
        occupied = sum(int(((o["observed"] + o["occluded"]) > 0.5).sum())
                       for o in (georef.occupancy_at(out, k, points) for k in range(8)))
        t3 = time.perf_counter()
        build.append((t1 - t0) * 1e3)
        run.append((t2 - t1) * 1e3)
        read.append((t3 - t2) * 1e3)
        rss.append(rss_mib())
        if frame["step"] % 10 == 0:
            print(f"step {frame['step']}: {occupied} of {len(points) * 8} lattice points occupied over the 8 waypoints")
    if not build:
        print("no frame could be built", file=sys.stderr)
        return 1
    print(f"frames replayed: {len(build)} ({skipped} skipped: ego not valid)")
    print(f"frame -> inputs  {percentiles(build)}")
    print(f"model            {percentiles(run)}")
    print(f"read-back        {percentiles(read)}")
    settled = min(len(rss), 5)
    later = rss[settled - 1:]
    print(f"resident memory: {rss[settled - 1]:.1f} MiB after {settled} frames, {min(later):.1f} .. {max(later):.1f} MiB "
          f"from then on (growth {max(later) - rss[settled - 1]:.2f} MiB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
