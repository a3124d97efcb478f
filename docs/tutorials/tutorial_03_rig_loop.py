"""
Closing the loop on a rig: the external-plant protocol and the live tracker
===========================================================================

On a rig nothing is simulated: the valves take pressures, a camera delivers frames, and
``cilia`` sits in between. This tutorial builds that loop with the two pieces a rig provides,
each behind a small interface, and a simulated rig standing in for both so that the page runs:

* **the valves** — any object with ``reset()`` and ``step(pressure, dt)``
  (:class:`cilia.plants.Plant`): here a simulated cilium (:class:`cilia.plants.ModelPlant`);
* **the camera** — a function that returns the latest frame: here a renderer
  (:func:`cilia.vision.pcc_camera`); on a rig, OpenCV's ``VideoCapture``.

The live :class:`cilia.vision.Tracker` measures each frame (curvatures, flags, latency), and
:class:`cilia.vision.TrackedPlant` joins valves, camera and tracker into one plant that
:func:`cilia.simulate_external` drives with the controller, exactly as it drives a simulator.

*Short settings* (``CILIA_DOCS_QUICK=1``): 3 s of closed loop instead of 6 (the metrics are
those of the last full cycle; the first is the approach from rest).
"""

# %%
# The parts a rig replaces
# ------------------------
# Lines marked ``REPLACE`` are the ones a rig swaps for its own drivers.

import os

import matplotlib.pyplot as plt
import numpy as np

import cilia
from cilia import render, vision
from cilia.plants import Measurement, ModelPlant

QUICK = os.environ.get("CILIA_DOCS_QUICK") == "1"
DURATION = 3.0 if QUICK else 6.0
FPS = 100.0  # the camera's frame rate

model = cilia.CiliumParams.default()  # REPLACE: your identified model, CiliumParams.load(...)
bench = model.scaled(stiffness=1.1, area=0.95)  # the cilium on the bench is not the model


class Valves:
    """The valve driver (REPLACE): ``step`` commands the pressures and returns when ``dt`` has
    passed. On a rig it writes the two valve set-points (Pa) and waits for the next tick of the
    control clock; the cilium's state is then only known through the camera."""

    def __init__(self, params):
        self.cilium = ModelPlant(params)  # stands in for the real cilium and its valves

    @property
    def state(self):  # only the stand-in camera below uses it
        return self.cilium.state

    def reset(self) -> Measurement:
        self.cilium.reset()
        return Measurement(q=np.zeros(2))

    def step(self, pressure, dt) -> Measurement:
        measured = self.cilium.step(pressure, dt)
        return Measurement(q=measured.q, tip=measured.tip)


scene = render.Scene(lengths=tuple(bench.length))  # a 640x480 backlit view of the cilium
camera = vision.pcc_camera(scene, seed=1)  # REPLACE: lambda _: capture.read()[1]

# %%
# Calibration and the tracker
# ---------------------------
# On a rig, calibrate from a frame of the cilium at rest (straight):
# ``vision.estimate_calibration(frame, lengths=..., diameter=...)``. The stand-in scene knows
# its exact calibration.

calibration = scene.calibration()
tracker = vision.Tracker(calibration)
plant = vision.TrackedPlant(Valves(bench), camera, tracker, fps=FPS)
assert isinstance(plant, cilia.plants.Plant)  # reset() and step(): the protocol
print(calibration)

# %%
# The loop
# --------
# The controller is told what the camera gives (one frame late, every 10 ms): its gains are
# designed for that delay, and its estimator carries the state between frames. The tracker's
# frame arrives one frame after its exposure, which ``Sensing(latency=1 / FPS)`` says.

loop = cilia.TipLoop.design(model, frequency=1.0)
sensing = cilia.Sensing(latency=1 / FPS)
controller = cilia.Controller(model, loop, law="robust", sensing=cilia.Sensing.camera(FPS))
run = cilia.simulate_external(
    plant, controller, duration=DURATION, control_period=1e-3, sensing=sensing
)
m = run.metrics
print(
    f"{plant.frames} frames, {plant.held} held; area {100 * m.area_ratio:.1f}% of the "
    f"desired loop, RMS tip error {1e6 * m.tracking_rms:.1f} um, valves saturated "
    f"{100 * max(m.saturation_fraction):.1f}% of the time"
)
print(tracker.stats)

# %%
# What the tracker measured against the cilium's true curvatures, and where the tip went.

frames = np.isfinite(run.q_measured[:, 0])
fig, (ax, bx) = plt.subplots(1, 2, figsize=(9, 3.8))
ax.plot(run.time, run.q[:, 0], lw=1, label="$q_1$ true")
ax.plot(run.time, run.q[:, 1], lw=1, label="$q_2$ true")
ax.plot(run.time[frames], run.q_measured[frames, 0], ".", ms=3, label="$q_1$ tracked")
ax.plot(run.time[frames], run.q_measured[frames, 1], ".", ms=3, label="$q_2$ tracked")
ax.set_xlabel("time [s]")
ax.set_ylabel("curvature [1/m]")
ax.legend(fontsize=7)
desired = loop.points(400)
desired = np.vstack([desired, desired[:1]])  # closed for the plot
bx.plot(*(1e3 * desired.T), "k--", lw=1, label="desired")
last = run.time > run.time[-1] - 1.0
bx.plot(*(1e3 * run.tip[~last].T), lw=0.8, color="0.7", label="tip, approach from rest")
bx.plot(*(1e3 * run.tip[last].T), lw=1.5, label="tip, last cycle")
bx.set_aspect("equal")
bx.set_xlabel("tip x [mm]")
bx.set_ylabel("tip y [mm]")
bx.legend(fontsize=7)
fig.tight_layout()

# %%
# On the rig
# ----------
# * ``camera``: ``capture = cv2.VideoCapture(0)`` and ``lambda _: capture.read()[1]``, or feed
#   frames to ``Tracker.update(frame, time)`` yourself; ``Tracker.stream(0, realtime=True)``
#   keeps only the newest frame and counts the dropped ones.
# * ``Valves.step``: write the set-points, then wait for the control clock. The loop above is
#   the same code; ``simulate_external`` calls ``step`` once per control period.
# * The tracker's latency is wall time: measure it on your machine (``tracker.stats``) and give
#   the controller the delay the camera and tracker add (``Sensing(latency=...)``).
# * ``cilia track-video --camera 0`` shows the tracked curvatures live in the terminal, to
#   check the calibration before closing the loop.
