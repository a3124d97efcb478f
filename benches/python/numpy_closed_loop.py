"""The paper's closed loop in pure NumPy, for timing against the Rust simulator.

Same work as the Rust benchmark: the CLIK reference (corrected eq. (4)) and the computed-torque
law (corrected eq. (5)) on the nominal cilium, the law evaluated at every RK4 stage
(continuous-time control), 10 s of the design loop at ``dt = 1e-4`` s. The model is the
independent reference of ``tests/python/numpy_reference.py`` (quadrature and complex-step
kinematics, finite-difference Christoffel symbols), one Python-level step at a time.

Run ``python benches/python/numpy_closed_loop.py`` to time a short run and extrapolate.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "tests" / "python"))
import numpy_reference as nr


def run_closed_loop(
    duration: float = 10.0,
    dt: float = 1e-4,
    frequency: float = 0.5,
    q0: np.ndarray | None = None,
    record_every: int = 1,
) -> dict[str, np.ndarray]:
    """Closed loop of the paper's controller on the nominal cilium.

    Parameters
    ----------
    duration : float, optional
        Simulated time (s).
    dt : float, optional
        Plant RK4 step (s).
    frequency : float, optional
        Frequency of the design loop (cycles/s).
    q0 : ndarray, shape (2,), optional
        Initial curvatures (1/m), at rest; default straight (``q = 0``), where ``J_tip`` is
        singular and the damped least squares is active.
    record_every : int, optional
        Recording period in plant steps.

    Returns
    -------
    dict of str to ndarray
        The fields of :class:`numpy_reference.ClosedLoopResult`: ``time`` (n,), and ``q``,
        ``qd``, ``pressure``, ``unsaturated``, ``qbar``, ``qbar_dot``, ``qbar_ddot``, ``tip``,
        ``tip_desired``, each (n, 2).
    """
    result = nr.closed_loop(
        nr.nominal(),
        q0,
        None,
        frequency=frequency,
        dt=dt,
        duration=duration,
        record_every=record_every,
    )
    return {f.name: getattr(result, f.name) for f in dataclasses.fields(result)}


def main() -> None:
    """Time a short run and extrapolate to the benchmark's 10 s."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=0.2, help="simulated seconds to time")
    parser.add_argument("--dt", type=float, default=1e-4, help="plant step (s)")
    parser.add_argument("--frequency", type=float, default=0.5, help="design loop (cycles/s)")
    parser.add_argument("--target", type=float, default=10.0, help="duration to extrapolate to (s)")
    args = parser.parse_args()

    run_closed_loop(duration=10 * args.dt, dt=args.dt, frequency=args.frequency)  # warm caches
    start = time.perf_counter()
    out = run_closed_loop(duration=args.duration, dt=args.dt, frequency=args.frequency)
    elapsed = time.perf_counter() - start
    steps = len(out["time"]) - 1
    per_step = elapsed / steps
    target_steps = round(args.target / args.dt)
    print(f"numpy closed loop: {steps} steps in {elapsed:.3f} s = {per_step * 1e3:.3f} ms/step")
    print(
        f"extrapolated to {args.target:g} s at dt = {args.dt:g} s ({target_steps} steps): "
        f"{per_step * target_steps:.1f} s"
    )
    err = np.linalg.norm(out["tip"][-1] - out["tip_desired"][-1])
    print(f"tip error at t = {out['time'][-1]:g} s: {err:.3e} m")


if __name__ == "__main__":
    main()
