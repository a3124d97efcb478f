"""
The same pipeline on a Cosserat-rod cilium, behind a camera
===========================================================

A model that tracks itself proves little: a real cilium is a continuum, its higher bending
modes relax within a millisecond, its tip sits off the tip of two constant-curvature arcs,
and a camera sees it late and noisily (:doc:`../concepts/limits`). This tutorial runs the
whole loop on :class:`cilia.plants.RodCilium`, a Cosserat rod simulated by PyElastica from the
same geometry as the shipped cilium (install with ``pip install ".[rod]"``):

1. drive it open loop and identify a model from what a camera would see of it;
2. design a loop inside that model's reach and track it with the robust law, measured every
   millisecond;
3. the same seen through a 100-fps and a 25-fps camera, one frame late, with 0.5% noise.

Every metric is taken on the rod's own tip, not on the PCC tip of the measured curvatures.

*Short settings* (``CILIA_DOCS_QUICK=1``): 4 s of open-loop data (two cycles) instead of 6,
2 s of each closed loop instead of 5, and no 25-fps run (the README gives its figure: stable,
RMS tip error 1.2% of the loop's size). The rod's masses are scaled by 16 (``inertia_scale``),
a documented speed-up that leaves the closed loop unchanged (the inertial time stays below a
tenth of the control period).
"""

# %%
# Open-loop data and a model
# --------------------------

import os

import matplotlib.pyplot as plt
import numpy as np

import cilia
from cilia import identify
from cilia.plants import RodCilium

QUICK = os.environ.get("CILIA_DOCS_QUICK") == "1"
OPEN_LOOP, CLOSED_LOOP = (4.0, 2.0) if QUICK else (6.0, 5.0)

rod = RodCilium(inertia_scale=16)
drive = cilia.Trapezoid(period=2.0)
open_loop = cilia.simulate_external(
    rod, drive, duration=OPEN_LOOP, control_period=1e-3, record_period=1e-2
)
data = identify.identification_data(open_loop.time, open_loop.q, drive, period=2.0)
fit = identify.identify_coupled(data, cilia.CiliumParams.from_geometry())
model = fit.params
print(
    "identified k/a:",
    [f"{k / a:.4g} Pa m" for k, a in zip(model.stiffness, model.area, strict=True)],
)

# %%
# The coupled-drag identification (:func:`cilia.identify.identify_coupled`) fits one drag
# coefficient of the full resistive drag matrix: the rod's segments drag each other, which the
# paper's diagonal damping cannot represent.
#
# Tracking, measured every millisecond, then through cameras
# -----------------------------------------------------------
# The loop is fitted inside the pressures the model says the valves give at 1 cycle/s. For a
# camera, the controller is told what it will get (``sensing``): its gains are designed for
# the delay, and its estimator (:class:`cilia.Estimator`) predicts ``q`` and ``q'`` between
# frames from the model and the commanded pressure.

loop = cilia.TipLoop.design(model, frequency=1.0)
cases = {
    "every ms": None,
    "100 fps camera": cilia.Sensing.camera(100, noise=0.005, params=model),
    "25 fps camera": cilia.Sensing.camera(25, noise=0.005, params=model),
}
if QUICK:
    del cases["25 fps camera"]
runs = {}
for label, sensing in cases.items():
    controller = cilia.Controller(model, loop, law="robust", sensing=sensing)
    runs[label] = cilia.simulate_external(
        rod, controller, duration=CLOSED_LOOP, control_period=1e-3, sensing=sensing
    )
    m = runs[label].metrics
    print(
        f"{label:>15}: area {100 * m.area_ratio:5.1f}% of the desired, RMS tip error "
        f"{100 * m.tracking_rms / np.sqrt(abs(loop.area) / np.pi) / 2:.2f}% of the loop's size, "
        f"valves saturated {100 * max(m.saturation_fraction):.1f}%"
    )

# %%
# The rod's own tip over the last cycle of each run, against the desired loop and the open
# loop (which, driven by one trapezoid on both valves, beats the other way round: on this rod
# the tip segment is the faster one).

fig, ax = plt.subplots(figsize=(6, 4.8))
desired = loop.points(400)
desired = np.vstack([desired, desired[:1]])  # closed for the plot
ax.plot(*(1e3 * desired.T), "k--", lw=1, label="desired loop")
for label, run in runs.items():
    last = run.time > run.time[-1] - 1.0
    ax.plot(*(1e3 * run.tip[last].T), lw=1.5, label=label)
tail = open_loop.time > open_loop.time[-1] - 2.0
ax.plot(*(1e3 * open_loop.tip[tail].T), color="0.6", lw=1, label="open loop (2-s trapezoid)")
ax.set_aspect("equal")
ax.set_xlabel("tip x [mm]")
ax.set_ylabel("tip y [mm]")
ax.legend(fontsize=8)
fig.tight_layout()

# %%
# What changes with camera-rate sensing: the loop still closes (the estimator carries it
# between frames), the area stays near the desired one, and the tip error grows with the
# frame interval. The error that remains at every-ms sensing is the continuum's tip sitting off
# the PCC tip; the robust law's tip learning (``tip_learning``) corrects it over a few cycles
# from measured tips.
