"""
From one video to an identified model and a validated controller
=================================================================

You have a cilium, its geometry (segment lengths, diameter) and one video of it beating under
the paper's open-loop pressure pattern: both valves on the same trapezoid, 8 s per cycle,
filmed at 25 fps with the valves' clicks on the sound track. This tutorial goes from that
video to a model of *your* cilium and a controller that makes its tip trace the design loop.

On a rig the video is the one you recorded. Here a "true" cilium stands in for it: the shipped
default cilium made 10% stiffer, with 5% less actuation area and the full coupled drag (a
model the identification cannot represent exactly), filmed by :mod:`cilia.render`.

*Short settings* (``CILIA_DOCS_QUICK=1``, the docs build in CI): 3 filmed cycles instead of 6.
"""

# %%
# The cilium and its video
# ------------------------
# Everything is SI: curvatures ``q`` in 1/m, pressures in Pa, lengths in m
# (:doc:`../concepts/conventions`).

import os
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

import cilia
from cilia import identify, render, sync, video

QUICK = os.environ.get("CILIA_DOCS_QUICK") == "1"
CYCLES = 3 if QUICK else 6
CLOSED_LOOP = 6.0  # three cycles at 0.5 cycle/s: the metrics are the last cycle's
work = Path(tempfile.mkdtemp(prefix="cilia-tutorial-"))

true = (
    cilia.CiliumParams.default()
    .scaled(stiffness=1.1, area=0.95)
    .replace(name="the true cilium", damping_model="full_drag")
)
period, lead_in, fps = 8.0, 1.0, 25.0
wave = cilia.Trapezoid(period=period, delay=lead_in, cycles=CYCLES)
filmed = cilia.simulate(
    true, duration=lead_in + CYCLES * period, pressure=wave, record_period=1 / fps, dt=5e-5
)
clip = render.render_video(
    work / "experiment.mp4",
    filmed.q,
    fps=fps,
    schedule=wave,
    audio="mux",
    scene=render.Scene(size=(640, 480), lengths=true.length),
)
print(clip.path.name, len(clip.times), "frames")

# %%
# Curvatures from the video
# -------------------------
# :func:`cilia.vision.extract` calibrates on the first frame (the cilium straight at rest:
# scale, base position and direction), refines the base pose over the first frames, and then
# fits two arcs to each frame's centreline. No region of interest is needed. Every frame gets a
# row, with flags saying why a frame could not be measured.

extraction = video.extract(clip.path, work / "curvatures.csv", lengths=true.length)
print(extraction.summary)
error = extraction.q - filmed.q[: len(extraction.q)]
print(
    "RMS error, % of each segment's range:",
    np.round(100 * np.sqrt(np.nanmean(error**2, axis=0)) / np.ptp(filmed.q, axis=0), 3),
)

# %%
# When the valves switched
# ------------------------
# The pressure the cilium felt is known only as a schedule; the valves' clicks on the sound
# track place it in video time (:mod:`cilia.sync`).

samples, rate = sync.read_audio(clip.path)
clicks = sync.detect_clicks(samples, rate)
timing = sync.fit_offset(
    clicks,
    cilia.Trapezoid(period=period),
    curvature_times=extraction.time,
    curvatures=extraction.q,
)
offset = timing.offset
print(f"{len(clicks)} clicks; schedule offset {offset:.4f} s (true {lead_in % period:.4f} s)")

fig, ax = plt.subplots(figsize=(7, 3.2))
ax.plot(extraction.time, extraction.q[:, 0], ".", ms=2, label="$q_1$ measured")
ax.plot(extraction.time, extraction.q[:, 1], ".", ms=2, label="$q_2$ measured")
ax2 = ax.twinx()
schedule = cilia.Trapezoid(period=period, delay=offset)
t = extraction.time
ax2.plot(t, schedule.pressures(t)[:, 0] / 1e3, color="0.5", lw=0.8, label="$P_1$ (synchronised)")
ax.set_xlabel("video time [s]")
ax.set_ylabel("curvature [1/m]")
ax2.set_ylabel("pressure [kPa]")
ax.legend(loc="upper left", fontsize=8)
fig.tight_layout()

# %%
# A model of this cilium
# ----------------------
# Identification needs what the geometry gives (lengths, masses: the prior) and the measured
# curvatures with the synchronised pressures. Its default formulation regresses the pressures
# on the model's terms and so estimates the ratios ``k/a`` and ``d/a`` the controller needs
# (the paper's eq. 3 is degenerate when inertia is tiny: :doc:`../concepts/paper_corrections`).

prior = cilia.CiliumParams.from_geometry()
good = np.all(np.isfinite(extraction.q), axis=1)
data = identify.identification_data(
    extraction.time[good],
    extraction.q[good],
    cilia.Trapezoid(period=period, delay=offset),
    derivatives="fold",
    period=period,
    t0=offset,
)
report = identify.identify(data, prior)
model = report.params
print(report.summary())
for i in range(2):
    found = model.stiffness[i] / model.area[i]
    actual = true.stiffness[i] / true.area[i]
    print(
        f"k{i + 1}/a{i + 1}: identified {found:.4g} Pa m, true {actual:.4g} Pa m "
        f"({100 * (found / actual - 1):+.2f}%)"
    )

# %%
# A controller for it, validated on the cilium
# --------------------------------------------
# The design loop is fitted inside the pressures the *identified* model says the valves can
# give at the loop's frequency; the robust law's gains are designed for a 1-kHz sampled loop
# (:doc:`../concepts/pressure_laws`). Validation runs it on the true cilium, which is not the
# model, against the open loop the video showed.

frequency = 0.5
loop = cilia.TipLoop.design(model, frequency=frequency)
controller = cilia.Controller(model, loop, law="robust")
print(controller.design.summary())
closed = cilia.simulate(
    true,
    duration=CLOSED_LOOP,
    controller=controller,
    control_period=1e-3,
    x0=[*loop.start_curvature, 0.0, 0.0],
)
open_loop = cilia.simulate(
    true, duration=2 / frequency, pressure=cilia.Trapezoid(period=1 / frequency)
)
m = closed.metrics
print(
    f"closed loop: {100 * m.area_ratio:.1f}% of the desired area, RMS tip error "
    f"{1e6 * m.tracking_rms:.1f} um, valves saturated {100 * max(m.saturation_fraction):.1f}% "
    f"of the time ({closed.integrator}, step {closed.dt:g} s)"
)
print(
    f"open loop at {frequency} cycle/s: {open_loop.metrics.swept_area / loop.area:+.2f} x the "
    "desired area (negative: it beats the other way round)"
)

fig, ax = plt.subplots(figsize=(5.5, 4.5))
desired = loop.points(400)
desired = np.vstack([desired, desired[:1]])  # closed for the plot
last = closed.time > closed.time[-1] - 1 / frequency
ax.plot(*(1e3 * desired.T), "k--", lw=1, label="desired loop")
ax.plot(*(1e3 * closed.tip[last].T), lw=2, label="robust law, last cycle")
ax.plot(*(1e3 * open_loop.tip[open_loop.time > 1 / frequency].T), lw=1, label="open loop")
ax.set_aspect("equal")
ax.set_xlabel("tip x [mm]")
ax.set_ylabel("tip y [mm]")
ax.legend(fontsize=8)
fig.tight_layout()

# %%
# What to take to the rig: ``model.save("my_cilium.toml")`` keeps the identified parameters;
# ``cilia track --config my_cilium.toml --frequency 0.5`` runs this controller from the command
# line, and :doc:`tutorial_03_rig_loop` drives real valves with it.
