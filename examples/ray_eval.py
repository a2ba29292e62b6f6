#!/usr/bin/env python3
"""Evaluate STrajNet on Waymo Open Motion TFRecord shards with Ray Data, on one machine or a
Ray cluster, giving exactly the numbers of ``strajnet eval``.

The work is cut into ``--tasks`` stripes, as ``strajnet eval --shard K/N`` cuts it: stripe K
is records K, K+N, K+2N, ... counted across all files in order (every worker reads the files,
from storage all workers see, and builds only its own records). A Ray Data pipeline of the
stripe numbers goes through ``map_batches`` with a callable class: each of ``--workers`` actors
loads one ``strajnet.Engine`` once and, for each stripe it is given, streams the scenes
(``strajnet.read_scenes``), runs the model and adds the scenes to a ``strajnet.Aggregate``. The
stripes' aggregates come back as JSON (their exact fixed-point sums) and are merged on the
driver: merging exact sums in any order gives the digits one process gives.

    python examples/ray_eval.py RECORDS... [--weights W] [--workers 2] [--tasks 8] [--json]
    python examples/ray_eval.py RECORDS... --address auto          # an existing Ray cluster

See docs/python.md for running it on a cluster.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

# Local Ray instances need no usage reporting (and CI has no network).
os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")

import ray  # noqa: E402

import strajnet  # noqa: E402


class Evaluator:
    """One per Ray actor: the engine is loaded once; each batch holds stripe numbers."""

    def __init__(self, records, tasks, weights, preset, seed, backend, limit):
        self.records, self.tasks, self.limit = records, tasks, limit
        self.engine = strajnet.Engine(weights=weights, preset=preset, seed=seed, backend=backend)

    def __call__(self, batch):
        parts, scenes, seconds = [], [], []
        for k in batch["id"]:
            start = time.perf_counter()
            agg = strajnet.Aggregate()
            stripe = strajnet.read_scenes(self.records, self.engine.preset, shard=(int(k), self.tasks), limit=self.limit)
            for scene in stripe:
                agg.add(self.engine.run(scene), scene)
            parts.append(agg.to_json())
            scenes.append(agg.scenes)
            seconds.append(time.perf_counter() - start)
        return {"id": batch["id"], "aggregate": parts, "scenes": scenes, "seconds": seconds}


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("records", nargs="+", help="WOMD tf.Example TFRecord files (plain or gzip), paths every worker can read")
    p.add_argument("--weights", help="safetensors weights or a TF checkpoint (default: the deterministic weights of --seed)")
    p.add_argument("--seed", type=int, default=1, help="seed of the deterministic weights (without --weights)")
    p.add_argument("--preset", help="paper or challenge (default: the weights file's, else paper)")
    p.add_argument("--backend", default="auto", help="cpu, gpu or auto (per worker)")
    p.add_argument("--limit", type=int, help="only the first N records (as strajnet eval --limit)")
    p.add_argument("--workers", type=int, default=2, help="Engine actors (default 2)")
    p.add_argument("--cpus-per-worker", type=float, default=1, help="CPUs Ray reserves for each actor")
    p.add_argument("--gpus-per-worker", type=float, default=0, help="GPUs Ray reserves for each actor")
    p.add_argument("--tasks", type=int, help="stripes the records are cut into (default: 4 x workers)")
    p.add_argument("--address", help="an existing Ray cluster (`auto`, or ray://HEAD:10001); default: a local instance")
    p.add_argument("--num-cpus", type=int, default=2, help="CPUs of the local Ray instance (without --address)")
    p.add_argument("--json", action="store_true", help="print one JSON object (as strajnet eval --json) instead of a table")
    p.add_argument("--expect", help="a `strajnet eval --json` output: exit with status 1 unless the numbers are identical")
    return p.parse_args(argv)


def main(argv=None):
    args = parse_args(argv)
    tasks = args.tasks or 4 * args.workers
    records = [os.path.abspath(r) for r in args.records]
    if args.address:
        ray.init(address=args.address)
    else:
        ray.init(num_cpus=args.num_cpus, include_dashboard=False, object_store_memory=256 * 1024 * 1024)
    started = time.perf_counter()
    # The stripe numbers, made on the driver (no read tasks to compete with the actors for CPUs).
    ds = ray.data.from_items([{"id": k} for k in range(tasks)], override_num_blocks=tasks)
    results = ds.map_batches(
        Evaluator,
        fn_constructor_kwargs=dict(
            records=records, tasks=tasks, weights=args.weights, preset=args.preset, seed=args.seed,
            backend=args.backend, limit=args.limit,
        ),
        batch_size=1,
        compute=ray.data.ActorPoolStrategy(size=args.workers),
        num_cpus=args.cpus_per_worker,
        num_gpus=args.gpus_per_worker,
    ).take_all()
    total = strajnet.Aggregate()
    for row in sorted(results, key=lambda r: r["id"]):
        total.merge(strajnet.Aggregate.from_json(row["aggregate"]))
    elapsed = time.perf_counter() - started
    busy = sum(r["seconds"] for r in results)
    print(
        f"ray_eval: {total.scenes} scene(s) from {len(records)} file(s) in {len(results)} stripe(s) on {args.workers} "
        f"worker(s) in {elapsed:.1f} s (workers busy {busy:.1f} s)",
        file=sys.stderr,
    )
    summary = total.summary()
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(f"{summary['scenes']} scene(s)")
        for name in strajnet.METRIC_NAMES:
            print(f"{name:<36} {summary[name]:9.6f}")
    ray.shutdown()
    if args.expect:
        with open(args.expect) as f:
            expected = json.load(f)
        if expected != summary:
            diff = [k for k in expected if expected.get(k) != summary.get(k)]
            print(f"ray_eval: differs from {args.expect} in {diff}", file=sys.stderr)
            return 1
        print(f"ray_eval: identical to {args.expect} ({total.scenes} scenes, every value and count)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
