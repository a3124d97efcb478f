"""The Python bindings against the pure-NumPy reference on the same work.

1. Per-call model evaluation (tip + Jacobian, mass matrix, forward dynamics) for one
   configuration and for a batch of 10 000.
2. ``Controller.step`` overhead from Python (target: <= 1.5 µs per call).
2b. ``cilia.Cilium``'s layer over the raw binding ``_cilia.Model``: M + C for one
   configuration (targets: within 2x of the raw binding, <= 1.5 µs) and per configuration of a
   batch of 10 000 (target: within 1.5x of the Rust core's ``M + C`` bench, <= 100 ns).
3. A 10 s closed loop at dt = 1e-4 s (1e5 steps), the paper's law in continuous time from the
   design loop's start (target: >= 100x faster than NumPy; the NumPy run is timed over a shorter
   span and extrapolated per step).

Run: ``python benches/python/bench_bindings.py`` (after ``pip install .``).
"""

from __future__ import annotations

import argparse
import platform
import sys
import time
import timeit
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "tests" / "python"))
import numpy_closed_loop

import cilia
import numpy_reference as nr


def best(fn, number: int, repeat: int = 5) -> float:
    """Best time per call (s) over ``repeat`` batches of ``number`` calls."""
    return min(timeit.repeat(fn, number=number, repeat=repeat)) / number


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--numpy-seconds", type=float, default=0.1, help="NumPy closed loop span to time (s)"
    )
    args = parser.parse_args()

    params = cilia.CiliumParams.default()
    model = cilia.Cilium(params)
    ref = nr.nominal()
    rng = np.random.default_rng(0)
    q1 = np.array([300.0, 160.0])
    qd1 = np.array([-120.0, 45.0])
    p1 = np.array([60e3, 70e3])
    qn = rng.uniform(-2.0, 2.0, (10_000, 2)) / np.array(params.length)

    rows = []

    def compare(name, rust, numpy, n_rust, n_numpy):
        tr = best(rust, n_rust)
        tn = best(numpy, n_numpy, repeat=3)
        rows.append((name, tr, tn))

    compare(
        "tip + Jacobian, one q",
        lambda: (model.tip(q1), model.jacobian(q1)),
        lambda: (nr.tip(ref, q1), nr.tip_jacobian(ref, q1)),
        20_000,
        200,
    )
    compare(
        "mass matrix, one q",
        lambda: model.mass_matrix(q1),
        lambda: nr.mass_matrix(ref, q1),
        20_000,
        200,
    )
    compare(
        "forward dynamics, one state",
        lambda: model.forward_dynamics(q1, qd1, p1),
        lambda: nr.forward_dynamics(ref, q1, qd1, p1),
        20_000,
        50,
    )
    compare(
        "tip + Jacobian, 10 000 q",
        lambda: (model.tip(qn), model.jacobian(qn)),
        lambda: (nr.tip(ref, qn), nr.tip_jacobian(ref, qn)),
        20,
        2,
    )
    compare(
        "mass matrix, 10 000 q",
        lambda: model.mass_matrix(qn),
        lambda: nr.mass_matrix(ref, qn),
        20,
        1,
    )

    raw = model._model
    q1r, qd1r = q1.reshape(1, 2), qd1.reshape(1, 2)
    qdn = qn * 3.0
    m_c = {
        "raw binding": lambda q, qd: (raw.mass_matrix(q), raw.coriolis(q, qd)),
        "Cilium, two calls": lambda q, qd: (model.mass_matrix(q), model.coriolis(q, qd)),
        "Cilium.mass_and_coriolis": model.mass_and_coriolis,
    }
    layer = []
    for name, fn in m_c.items():
        one = (q1r, qd1r) if name == "raw binding" else (q1, qd1)
        layer.append((f"M + C, one q: {name}", best(lambda fn=fn, a=one: fn(*a), 50_000)))
    for name, fn in m_c.items():
        per_q = best(lambda fn=fn: fn(qn, qdn), 50) / len(qn)
        layer.append((f"M + C, per q of 10 000: {name}", per_q))

    ctl = cilia.Controller(params, cilia.TipLoop.design(params.length, 0.5), "robust")
    ctl.step(0.0, q1, np.zeros(2))
    t = [0.0]
    qz = np.zeros(2)

    def step_array():
        t[0] += 1e-4
        ctl.step(t[0], q1, qz)

    def step_values():
        t[0] += 1e-4
        ctl.step_values(t[0], 300.0, 160.0, 0.0, 0.0)

    def loop_overhead():
        t[0] += 1e-4

    overhead = best(loop_overhead, 200_000)
    ctl.reset(t[0], q1, qz)
    step_a = best(step_array, 200_000) - overhead
    ctl.reset(t[0], q1, qz)
    step_v = best(step_values, 200_000) - overhead

    start_q = np.array([1.35 / params.length[0], 0.8 / params.length[1]])
    ctl_paper = cilia.Controller(params, cilia.TipLoop.design(params.length, 0.5), "paper")
    start = time.perf_counter()
    cilia.simulate(
        params,
        duration=10.0,
        dt=1e-4,
        controller=ctl_paper,
        timing="continuous",
        record_period=1e-2,
        x0=[*start_q, 0.0, 0.0],
    )
    rust_loop = time.perf_counter() - start
    start = time.perf_counter()
    out = numpy_closed_loop.run_closed_loop(duration=args.numpy_seconds, dt=1e-4, q0=start_q)
    numpy_step = (time.perf_counter() - start) / (len(out["time"]) - 1)
    numpy_loop = numpy_step * 1e5

    print(
        f"machine: {platform.processor() or platform.machine()}, Python {platform.python_version()}"
    )
    print(f"{'work':34s} {'Rust':>12s} {'NumPy':>12s} {'speed-up':>10s}")
    for name, tr, tn in rows:
        print(f"{name:34s} {tr * 1e6:10.2f}µs {tn * 1e6:10.1f}µs {tn / tr:9.0f}x")
    print(
        f"{'10 s closed loop (1e5 steps)':34s} {rust_loop * 1e3:10.1f}ms {numpy_loop:10.1f} s "
        f"{numpy_loop / rust_loop:9.0f}x"
    )
    for name, t_call in layer:
        print(f"{name:42s} {t_call * 1e9:9.0f} ns")
    print(f"Controller.step (array in/out):   {step_a * 1e6:.3f} µs per call (target <= 1.5 µs)")
    print(f"Controller.step_values (floats):  {step_v * 1e6:.3f} µs per call")


if __name__ == "__main__":
    main()
