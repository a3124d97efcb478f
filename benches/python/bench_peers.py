"""cilia beside its peers on the same machine: JSRM's planar PCS model and Pinocchio.

What issue 14 compares: ``M + C`` for one configuration and per configuration of a batch of
10 000, and a 10-s open loop integrated by RK4. cilia is timed through its documented API
(``cilia.Cilium``, ``cilia.simulate``). JSRM 0.0.18 (JAX) is the two-segment planar
piecewise-constant-strain model with bending strains only: the same 2-DOF PCC cilium (3 + 5
mm, r = 0.5 mm, PDMS plus glycerol's added mass, cilia's stiffness moduli and diagonal
damping), jitted, timed blocking on every call and pipelined (JAX's asynchronous dispatch, one
block at the end); its open loop is RK4 at the same 5e-5 s in ``lax.scan`` under a constant
torque, and must stay finite or the bench fails. Pinocchio's figure is a generic 2-DOF planar
arm (two revolute joints), ``crba`` + ``computeCoriolisMatrix``: the floor of a rigid-body
library's call from Python.

The peers are not dependencies of cilia: ``pip install pin jsrm`` (into a virtual environment
with cilia installed) to run this; a peer that is not installed is reported as such.

Run: ``python benches/python/bench_peers.py``.
"""

from __future__ import annotations

import platform
import time

import numpy as np

import cilia

BATCH = 10_000


def best_per_call(fn, calls: int, repeats: int = 7) -> float:
    """Best over ``repeats`` of the mean wall time of ``calls`` calls (s)."""
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(calls):
            fn()
        best = min(best, (time.perf_counter() - t0) / calls)
    return best


def cilia_rows() -> dict[str, float]:
    cilium = cilia.Cilium(cilia.CiliumParams.default())
    q = np.array([300.0, 160.0])
    qd = np.array([-120.0, 45.0])
    rng = np.random.default_rng(0)
    qs = rng.uniform(-600, 600, (BATCH, 2))
    qds = rng.uniform(-300, 300, (BATCH, 2))
    one = best_per_call(lambda: cilium.mass_and_coriolis(q, qd), 20_000)
    batch = best_per_call(lambda: cilium.mass_and_coriolis(qs, qds), 20) / BATCH
    params = cilia.CiliumParams.default()
    trapezoid = cilia.Trapezoid(period=1.0)
    cilia.simulate(params, duration=0.1, dt=5e-5, pressure=trapezoid, integrator="rk4")

    def loop() -> None:
        cilia.simulate(
            params, duration=10.0, dt=5e-5, pressure=trapezoid, integrator="rk4", record_period=1e-2
        )

    return {"one": one, "batch": batch, "loop": best_per_call(loop, 1, repeats=3)}


def jsrm_rows() -> dict[str, float] | None:
    try:
        import jax
        import jax.numpy as jnp
        import jsrm
        from jsrm.systems import planar_pcs
    except ImportError:
        return None
    from pathlib import Path

    jax.config.update("jax_enable_x64", True)
    path = Path(jsrm.__file__).parent / "symbolic_expressions" / "planar_pcs_ns-2.dill"
    selector = jnp.array([True, False, False, True, False, False])
    _, _, dynamical_matrices, _ = planar_pcs.factory(path, strain_selector=selector)
    params = {
        "th0": jnp.array(0.0),
        "l": jnp.array([3e-3, 5e-3]),
        "r": jnp.array([0.5e-3, 0.5e-3]),
        # PDMS plus glycerol's added mass (ρ_f π r² L per segment, as cilia's default has it).
        "rho": jnp.array([1030.0 + 1261.0, 1030.0 + 1261.0]),
        "g": jnp.array([0.0, 0.0]),
        "E": jnp.array([0.38e6, 0.09e6]),
        "G": jnp.array([0.13e6, 0.03e6]),
        # cilia's diagonal damping at q = 0 (N·m²·s), on the bending strains.
        "D": jnp.diag(jnp.array([4.477e-12, 0, 0, 8.471e-13, 0, 0])),
    }
    q = jnp.array([300.0, 160.0])
    qd = jnp.array([-120.0, 45.0])

    @jax.jit
    def m_and_c(q, qd):
        b, c, *_ = dynamical_matrices(params, q, qd)
        return b, c

    b, _ = jax.block_until_ready(m_and_c(q, qd))
    # The same cilium: a positive definite 2×2 mass matrix (a timing of garbage would not count).
    if b.shape != (2, 2) or not bool(jnp.all(jnp.linalg.eigvalsh(b) > 0)):
        raise RuntimeError(f"JSRM's mass matrix is not a positive definite 2x2: {b}")
    blocked = best_per_call(lambda: jax.block_until_ready(m_and_c(q, qd)), 2000)

    def pipelined_run():
        out = None
        for _ in range(2000):
            out = m_and_c(q, qd)
        jax.block_until_ready(out)

    pipelined = best_per_call(pipelined_run, 1, repeats=5) / 2000
    rng = np.random.default_rng(0)
    qs = jnp.asarray(rng.uniform(-600, 600, (BATCH, 2)))
    qds = jnp.asarray(rng.uniform(-300, 300, (BATCH, 2)))
    batched = jax.jit(jax.vmap(m_and_c))
    jax.block_until_ready(batched(qs, qds))
    batch = best_per_call(lambda: jax.block_until_ready(batched(qs, qds)), 5) / BATCH

    def rhs(x, tau):
        q, qd = x[:2], x[2:]
        b, c, g, k, d, alpha = dynamical_matrices(params, q, qd)
        qdd = jnp.linalg.solve(b, alpha @ tau - c @ qd - g - k - d @ qd)
        return jnp.concatenate([qd, qdd])

    dt, steps = 5e-5, 200_000

    @jax.jit
    def open_loop(x0):
        tau = jnp.array([1.79e-8, 4.07e-9])  # cilia's A P at 60 and 70 kPa (N·m²)

        def step(x, _):
            k1 = rhs(x, tau)
            k2 = rhs(x + 0.5 * dt * k1, tau)
            k3 = rhs(x + 0.5 * dt * k2, tau)
            k4 = rhs(x + dt * k3, tau)
            return x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4), None

        return jax.lax.scan(step, x0, None, length=steps)[0]

    x0 = jnp.array([1.0, 1.0, 0.0, 0.0])
    if not bool(jnp.all(jnp.isfinite(jax.block_until_ready(open_loop(x0))))):
        raise RuntimeError("JSRM's open loop did not stay finite")
    loop = best_per_call(lambda: jax.block_until_ready(open_loop(x0)), 1, repeats=3)
    return {
        "blocked": blocked,
        "pipelined": pipelined,
        "batch": batch,
        "loop": loop,
        "steps": steps,
    }


def pinocchio_rows() -> dict[str, float] | None:
    try:
        import pinocchio as pin
    except ImportError:
        return None
    model = pin.Model()
    parent = 0
    for i, length in enumerate([3e-3, 5e-3]):
        placement = pin.SE3.Identity()
        placement.translation = np.array([0.0, 3e-3 if i else 0.0, 0.0])
        joint = model.addJoint(parent, pin.JointModelRZ(), placement, f"bend{i}")
        inertia = pin.Inertia.FromCylinder(1e-6, 0.5e-3, length)
        model.appendBodyToJoint(joint, inertia, pin.SE3.Identity())
        parent = joint
    data = model.createData()
    q = np.array([0.9, 0.8])
    v = np.array([-0.36, 0.22])

    def m_and_c():
        pin.crba(model, data, q)
        pin.computeCoriolisMatrix(model, data, q, v)

    return {"one": best_per_call(m_and_c, 20_000)}


def main() -> None:
    print(f"machine: {platform.machine()}, Python {platform.python_version()}")
    c = cilia_rows()
    j = jsrm_rows()
    p = pinocchio_rows()

    def us(x: float) -> str:
        return f"{1e6 * x:.2f} µs"

    def ns(x: float) -> str:
        return f"{1e9 * x:.0f} ns"

    print("| work | cilia | JSRM 0.0.18 | Pinocchio |")
    print("| --- | --- | --- | --- |")
    jsrm_one = "not installed"
    if j is not None:
        jsrm_one = f"{us(j['blocked'])} blocked, {us(j['pipelined'])} pipelined"
    pin_one = "not installed" if p is None else f"{us(p['one'])} (2-DOF arm)"
    print(f"| M + C, one configuration | {us(c['one'])} | {jsrm_one} | {pin_one} |")
    jsrm_batch = "not installed" if j is None else f"{ns(j['batch'])} (vmap)"
    print(f"| M + C per configuration of {BATCH} | {ns(c['batch'])} | {jsrm_batch} | |")
    jsrm_loop = "not installed"
    if j is not None:
        jsrm_loop = f"{j['loop']:.2f} s"
    loop = f"{c['loop'] * 1e3:.0f} ms"
    print(f"| 10 s open loop, RK4 at 5e-5 s (2e5 steps) | {loop} | {jsrm_loop} | |")


if __name__ == "__main__":
    main()
