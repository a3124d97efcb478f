"""
Embedding the controller in valve-controller firmware
=====================================================

The per-step work of cilia — reference, pressure law, estimator, adaptation — is a Rust crate
that builds without the standard library: no allocator, no panics on the per-step path,
fixed-size ``nalgebra`` types. ``examples/valve_firmware`` is that loop as firmware runs it:
``#![no_std]``, ``#![no_main]``, its own panic handler, the hardware behind two traits. On a
desktop a simulated cilium stands in for the hardware, so the example runs and checks itself:
it exits 0 only if the tip tracked the design loop to within 2% of the loop's size.

This page builds and runs it (``cargo run --release`` in ``examples/valve_firmware``), then
reads it line by line. The crate's own reference is the `cargo doc output
<../rust/cilia/index.html>`_.
"""

# %%
# Build and run it
# ----------------

import subprocess
import time
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

import cilia

root = Path.cwd()
while not (root / "examples" / "valve_firmware").is_dir() and root != root.parent:
    root = root.parent
firmware = root / "examples" / "valve_firmware"
start = time.perf_counter()
build = subprocess.run(
    ["cargo", "build", "--release", "--quiet"],
    cwd=firmware,
    capture_output=True,
    text=True,
    check=True,
)
binary = firmware / "target" / "release" / "valve-firmware"
run = subprocess.run([str(binary)], capture_output=True, text=True, check=False)
print(
    f"built and ran in {time.perf_counter() - start:.1f} s; exit status {run.returncode} "
    f"(0: tracked within 2% of the loop's size, 1: did not, 2: a controller or plant error)"
)
print(f"binary size: {binary.stat().st_size / 1024:.0f} KiB (opt-level 's', panic = 'abort')")
assert run.returncode == 0

# %%
# The same loop, from Python
# --------------------------
# The firmware prints nothing (it has no ``std``); its verdict is its exit status. To see what
# it does, run the same core from Python: the same model, the same bench cilium (stiffness
# ×1.15 / ×0.9, area factors ×0.9 / ×1.1, the base's ``d0`` ×1.2), the same loop, law,
# adaptation, start and 1-kHz period. (The binding takes the rates from the simulator; the
# firmware filters finite differences of the measured curvatures, so the two differ a little.)

model = cilia.CiliumParams.default()
damping = [list(row) for row in model.damping]
damping[0][0] *= 1.2
bench = model.scaled(stiffness=(1.15, 0.9), area=(0.9, 1.1)).replace(
    damping=tuple(tuple(row) for row in damping)
)
loop = cilia.TipLoop.design(model.length, 0.5)
controller = cilia.Controller(model, loop, law="robust", adapt=True, check_reach=False)
q0 = [1.35 / model.length[0], 0.8 / model.length[1]]
run = cilia.simulate(
    bench, duration=8.0, controller=controller, control_period=1e-3, x0=[*q0, 0.0, 0.0], dt=5e-5
)
size = 2 * np.sqrt(abs(loop.area) / np.pi)
error = np.linalg.norm(run.tip - run.tip_ref, axis=1) / size
late = run.time >= 6.0
print(
    f"worst tip error over the last beat: {100 * error[late].max():.2f}% of the loop's size "
    "(the firmware's test: < 2%)"
)

fig, (ax, bx) = plt.subplots(1, 2, figsize=(9, 3.6))
desired = loop.points(400)
desired = np.vstack([desired, desired[:1]])  # closed for the plot
ax.plot(*(1e3 * desired.T), "k--", lw=1, label="desired loop")
ax.plot(*(1e3 * run.tip.T), lw=1.2, label="tip, 8 s from the firmware's start")
ax.set_aspect("equal")
ax.set_xlabel("tip x [mm]")
ax.set_ylabel("tip y [mm]")
ax.legend(fontsize=7)
bx.semilogy(run.time, 100 * error, lw=1)
bx.axhline(2.0, color="k", ls=":", lw=1)
bx.axvspan(6.0, 8.0, color="0.9")
bx.set_xlabel("time [s]")
bx.set_ylabel("tip error [% of the loop's size]")
bx.set_title("adaptation learns the bench cilium's k/a, d/a", fontsize=9)
fig.tight_layout()

# %%
# Line by line
# ------------
# **No standard library.** The crate attributes say so; everything comes from ``cilia`` built
# with ``default-features = false`` (see ``examples/valve_firmware/Cargo.toml``) and from
# ``nalgebra`` with ``libm`` for the maths.
#
# .. literalinclude:: ../../examples/valve_firmware/src/main.rs
#    :language: rust
#    :start-at: #![no_std]
#    :end-before: /// Where the curvatures come from
#
# **The hardware is two traits.** ``read`` returns the latest curvatures (1/m) from whatever
# measures them — a camera pipeline on the host streaming ``q`` over a serial link, strain
# sensors — and ``command`` writes the two valve set-points (Pa). On a board these wrap the
# link and the DAC; they are the only code a rig writes.
#
# .. literalinclude:: ../../examples/valve_firmware/src/main.rs
#    :language: rust
#    :start-at: /// Where the curvatures come from
#    :end-before: /// The firmware: controller settings
#
# **The firmware's state.** The controller's settings (``TrackingController``: law, reference,
# adaptation; plain data, ``Copy``), its memory (``TrackingState``: the reference's state, the
# integrators, the learnt multipliers), the control period, and a rate filter: sensors give
# ``q``, not ``q'``.
#
# .. literalinclude:: ../../examples/valve_firmware/src/main.rs
#    :language: rust
#    :start-at: /// The firmware: controller settings
#    :end-before:     /// One control period
#
# **One control period.** Measure, estimate the rate (a first-order filter on the finite
# difference), update the controller, command the valves. ``update`` returns a ``Result``: on
# an error (a reference that cannot be integrated, a non-finite measurement) the valves keep
# their last command, the safe choice for a pneumatic actuator. Nothing here allocates or can
# panic; ``tests/no_alloc.rs`` counts allocations of the same update and asserts zero.
#
# .. literalinclude:: ../../examples/valve_firmware/src/main.rs
#    :language: rust
#    :start-at:     /// One control period
#    :end-before: /// A simulated cilium standing in
#
# **The stand-in hardware.** A cilium simulated by the crate's own RK4 step, with parameters
# 10–20% off the controller's model (manufacturing spread). On a board this block does not
# exist.
#
# .. literalinclude:: ../../examples/valve_firmware/src/main.rs
#    :language: rust
#    :start-at: /// A simulated cilium standing in
#    :end-before: fn run() -> Option<f64>
#
# **The controller.** The design loop at 0.5 cycle/s fitted inside the model's reach
# (``TipLoop::design``), the robust law (inverse dynamics along the reference plus PI in
# pressure units, gains safe on a continuum cilium) and online adaptation of ``k/a`` and
# ``d/a``, which removes the few percent of tracking error the 10–20% parameter errors leave.
# The loop runs at 1 kHz for 8 s (four beats), and the worst tip error over the last beat is
# compared with the loop's size.
#
# .. literalinclude:: ../../examples/valve_firmware/src/main.rs
#    :language: rust
#    :start-at: fn run() -> Option<f64>
#    :end-before: #[no_mangle]
#
# **Entry point and panic handler.** A board's startup code calls ``main``; the panic handler
# would drive the valves to a safe state and reset (it is never reached on the per-step
# path). The last lines are desktop glue so that the ``no_std`` binary links under Linux.
#
# .. literalinclude:: ../../examples/valve_firmware/src/main.rs
#    :language: rust
#    :start-at: #[no_mangle]
#
# **What one update costs.** ``cargo bench`` measures the controller update on the host: 314 ns
# for the default robust law on a 2-vCPU AMD EPYC VM (``benches/README.md``), well inside a
# 1-ms period; a microcontroller without an FPU will need more, and the crate's per-step path
# is the same code.
