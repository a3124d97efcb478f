"""Monte Carlo of closed loops: N plants x 10 s, the robust law at 1 kHz.

Each plant is the default cilium with its stiffnesses, area factors and damping each scaled by
an independent normal factor (10% standard deviation, seeded), driven by the robust law
designed on the nominal model tracking the design loop at 1 cycle/s from rest at the loop's
start, recorded every 2 ms, through ``cilia.simulate_batch(records=False)`` (metrics only).

Timed in a fresh process per row so that the thread count (``RAYON_NUM_THREADS``) and the peak
resident memory (``ru_maxrss``) are the row's own: ROS2 at the 1-ms control period with 1 and 2
threads, and RK4 at 5e-5 s for comparison (over fewer plants, scaled per plant).
Targets (issue): 1000 x 10 s in <= 5 s on 2 cores, memory <= 200 MB at a 2-ms record period.

Run: ``python benches/python/bench_monte_carlo.py [--plants 1000]`` (after ``pip install .``).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys


def run(plants: int, integrator: str, seconds: float) -> dict:
    """One timed batch in this process (called in a child process)."""
    import resource
    import time

    import numpy as np

    import cilia

    nominal = cilia.CiliumParams.default()
    rng = np.random.default_rng(1)
    population = []
    for _ in range(plants):
        f = rng.normal(1.0, 0.1, 6).clip(0.5, 1.5)
        population.append(
            nominal.replace(
                stiffness=[nominal.stiffness[0] * f[0], nominal.stiffness[1] * f[1]],
                area=[nominal.area[0] * f[2], nominal.area[1] * f[3]],
                damping=[
                    [d * f[4] for d in nominal.damping[0]],
                    [d * f[5] for d in nominal.damping[1]],
                ],
            )
        )
    path = cilia.TipLoop.design(nominal.length, 1.0)
    controllers = [cilia.Controller(nominal, path, "robust") for _ in population]
    start = [1.35 / nominal.length[0], 0.8 / nominal.length[1], 0.0, 0.0]
    kwargs = dict(
        duration=seconds,
        controllers=controllers,
        control_period=1e-3,
        record_period=2e-3,
        x0=start,
        records=False,
        on_error="nan",
        integrator=integrator,
    )
    if integrator == "rk4":
        kwargs["dt"] = 5e-5
    t0 = time.perf_counter()
    out = cilia.simulate_batch(population, **kwargs)
    wall = time.perf_counter() - t0
    ratios = [m.area_ratio for m in out["metrics"] if m is not None]
    return {
        "wall_s": wall,
        "per_loop_ms": 1e3 * wall / plants,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "failed": int((~out["ok"]).sum()),
        "area_ratio_median": float(np.median(ratios)) if ratios else None,
        "integrator": out["integrator"],
    }


def child(plants: int, integrator: str, threads: int, seconds: float) -> dict:
    env = dict(os.environ, RAYON_NUM_THREADS=str(threads))
    here = os.path.dirname(os.path.abspath(__file__))
    code = (
        f"import json, sys; sys.path.insert(0, {here!r}); import bench_monte_carlo as b; "
        f"print(json.dumps(b.run({plants}, {integrator!r}, {seconds})))"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
    )
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--plants", type=int, default=1000, help="plants per ROS2 row")
    parser.add_argument("--rk4-plants", type=int, default=100, help="plants in the RK4 row")
    parser.add_argument("--seconds", type=float, default=10.0, help="simulated time per loop")
    args = parser.parse_args()
    print(f"# {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs")
    rows = [
        ("ros2", 1, args.plants),
        ("ros2", 2, args.plants),
        ("rk4", 2, args.rk4_plants),
    ]
    print(
        "| integrator | threads | plants | wall (s) | per loop (ms) "
        "| peak RSS (MB) | failed | median area ratio |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for integrator, threads, plants in rows:
        r = child(plants, integrator, threads, args.seconds)
        print(
            f"| {r['integrator']} | {threads} | {plants} | {r['wall_s']:.2f} | "
            f"{r['per_loop_ms']:.2f} | {r['peak_rss_mb']:.0f} | "
            f"{r['failed']} | {r['area_ratio_median']:.4f} |",
            flush=True,
        )


if __name__ == "__main__":
    main()
