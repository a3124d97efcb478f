"""Sweep throughput on Dask against the bare Rust batch.

The work: the robust law on the default cilium at ±10% spread of stiffness, area factors and
damping, 10-s closed loops (10 cycles at 1 cycle/s, 1-kHz control, ROS2 at 1 ms, metrics only).

Rows, each timed in a fresh process (thread counts are per process):
1. bare ``run_chunk`` (the Rust batch plus building the plants and rows) on 1 and 2 threads;
2. ``cilia.sweep`` on a local cluster of 1 and of 2 single-threaded workers, ``chunk`` plants
   per task, cluster start-up excluded (a client is made first and passed in); both the bare
   process and each worker first run one tiny untimed chunk (imports, first calls);
3. the per-task overhead of Dask: many tiny tasks (2 plants x 0.1 s) through the sweep minus
   the same chunks run bare, per task.
Then scaling efficiency (2 workers over twice 1 worker), the sweep's throughput over the bare
batch's on the same cores (target: >= 90% at >= 1000 plants per task) and the projected time of
10^6 plants on 100 cores at the measured per-core rate and efficiency.

Run: ``python benches/python/bench_sweep.py [--plants 8000 --chunk 1000]`` (after
``pip install '.[sweep]'``).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile


def _spec(plants: int, chunk: int, cycles: float = 10.0):
    from cilia.population import SweepSpec

    return SweepSpec(
        spreads=(0.1,),
        plants=plants,
        chunk=chunk,
        laws=("robust",),
        frequencies=(1.0,),
        cycles=cycles,
        name="bench",
    )


def _warm_up() -> None:
    """One tiny chunk: the imports and first-call costs a long sweep pays once per worker."""
    from cilia.population import chunk_keys, run_chunk

    tiny = _spec(2, 2, 0.1)
    run_chunk(tiny, chunk_keys(tiny)[0])


def bare(plants: int, chunk: int, cycles: float) -> dict:
    import time

    from cilia.population import chunk_keys, run_chunk

    spec = _spec(plants, chunk, cycles)
    keys = chunk_keys(spec)
    _warm_up()
    t0 = time.perf_counter()
    for k in keys:
        run_chunk(spec, k)
    return {"wall_s": time.perf_counter() - t0, "tasks": len(keys)}


def distributed_run(plants: int, chunk: int, cycles: float, workers: int) -> dict:
    import time

    import distributed

    from cilia.population import local_cluster, sweep

    spec = _spec(plants, chunk, cycles)
    with (
        local_cluster(workers) as cluster,
        distributed.Client(cluster) as client,
        tempfile.TemporaryDirectory() as tmp,
    ):
        # Workers import and warm up before the clock starts, as the bare run does.
        client.run(_warm_up)
        t0 = time.perf_counter()
        run = sweep(spec, os.path.join(tmp, "out"), client=client, summary=False)
        wall = time.perf_counter() - t0
    return {"wall_s": wall, "tasks": run.chunks}


def child(function: str, threads: int, *args) -> dict:
    env = dict(os.environ, RAYON_NUM_THREADS=str(threads))
    here = os.path.dirname(os.path.abspath(__file__))
    code = (
        f"import json, sys; sys.path.insert(0, {here!r}); import bench_sweep as b; "
        f"print(json.dumps(b.{function}(*{args!r})))"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
    )
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--plants", type=int, default=8000, help="plants per row")
    parser.add_argument("--chunk", type=int, default=1000, help="plants per task")
    parser.add_argument("--cycles", type=float, default=10.0, help="1-s cycles per loop")
    args = parser.parse_args()
    n, c, cy = args.plants, args.chunk, args.cycles
    print(f"# {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs")
    rate = {}
    print("| run | threads / workers | plants | tasks | wall (s) | plants x 10 s per second |")
    print("| --- | --- | --- | --- | --- | --- |")
    for label, fn, threads, extra in (
        ("bare run_chunk", "bare", 1, ()),
        ("bare run_chunk", "bare", 2, ()),
        ("cilia.sweep on a local cluster", "distributed_run", 1, (1,)),
        ("cilia.sweep on a local cluster", "distributed_run", 1, (2,)),
    ):
        r = child(fn, threads, n, c, cy, *extra)
        width = extra[0] if extra else threads
        rate[(fn, width)] = n * (cy / 10.0) / r["wall_s"]
        print(
            f"| {label} | {width} | {n} | {r['tasks']} | {r['wall_s']:.2f} | "
            f"{rate[(fn, width)]:.1f} |",
            flush=True,
        )
    # Per-task overhead: 40 tasks of 2 plants x 0.1 s on 2 workers, against the same bare.
    tiny_bare = child("bare", 1, 80, 2, 0.1)
    tiny_dask = child("distributed_run", 1, 80, 2, 0.1, 2)
    overhead = (tiny_dask["wall_s"] - tiny_bare["wall_s"] / 2) / tiny_dask["tasks"] * 2
    scaling = rate[("distributed_run", 2)] / (2 * rate[("distributed_run", 1)])
    efficiency = rate[("distributed_run", 2)] / rate[("bare", 2)]
    per_core = rate[("distributed_run", 2)] / 2
    projected = 1e6 / (per_core * 100)
    print()
    print(f"- scaling efficiency, 2 workers over 1: {100 * scaling:.0f}%")
    print(
        f"- sweep on 2 workers over the bare batch on 2 threads: {100 * efficiency:.0f}% "
        f"(target >= 90% at >= 1000 plants per task; here {c} per task)"
    )
    print(f"- Dask per-task overhead (tiny tasks, per worker): {1e3 * overhead:.1f} ms")
    print(
        f"- projected 10^6 plants x 10 s on 100 cores at {per_core:.1f} per core-second: "
        f"{projected:.0f} s ({projected / 60:.1f} min)"
    )


if __name__ == "__main__":
    main()
