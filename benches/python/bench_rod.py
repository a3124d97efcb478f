"""The Cosserat-rod plant's cost (wall seconds per simulated second) and the realistic loop's
overhead per update.

Run: ``python benches/python/bench_rod.py`` (needs ``pip install '.[rod]'``). Prints a
Markdown table; the numbers in the README and ``benches/README.md`` come from it.
"""

from __future__ import annotations

import time

import numpy as np

import cilia
from cilia.plants import ModelPlant, RodCilium


def rod_cost(elements, inertia_scale, seconds=1.0):
    rod = RodCilium(elements=elements, inertia_scale=inertia_scale)
    rod.reset()
    rod.step((60e3, 70e3), 1e-3)  # compile and warm up
    start = time.perf_counter()
    while rod.time < seconds:
        rod.step((60e3, 70e3), 1e-3)
    return (time.perf_counter() - start) / seconds, rod.dt


def loop_overhead(updates=5000):
    p = cilia.CiliumParams.default()
    loop = cilia.TipLoop.design(p, 0.5)
    ctl = cilia.Controller(p, loop, "robust")
    plant = ModelPlant(p, x0=[*loop.start_curvature, 0, 0])
    start = time.perf_counter()
    cilia.simulate_external(plant, ctl, duration=updates * 1e-3, control_period=1e-3)
    total = (time.perf_counter() - start) / updates
    # The plant alone, for the difference.
    plant.reset()
    start = time.perf_counter()
    for _ in range(updates):
        plant.step(np.array([60e3, 70e3]), 1e-3)
    alone = (time.perf_counter() - start) / updates
    return total, alone


def main() -> None:
    print("| rod | elements | inertia scale | step (s) | wall s per simulated s |")
    print("| --- | --- | --- | --- | --- |")
    for elements in ((12, 20), (8, 12)):
        for scale in (1.0, 4.0, 16.0):
            cost, dt = rod_cost(elements, scale)
            print(f"| default geometry | {elements} | {scale:g} | {dt:.2e} | {cost:.2f} |")
    total, alone = loop_overhead()
    print()
    print(
        f"simulate_external on ModelPlant: {total * 1e6:.0f} µs per 1-ms update, of which the "
        f"plant's own step {alone * 1e6:.0f} µs: the loop (estimator, controller, record) "
        f"costs {(total - alone) * 1e6:.0f} µs per update"
    )


if __name__ == "__main__":
    main()
