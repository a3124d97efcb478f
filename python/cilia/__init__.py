"""cilia: a robotic brain for soft pneumatic artificial cilia.

Measure a cilium's shape from video, identify a dynamic model of it, and drive its valves with
a model-based controller so that its tip traces a large, frequency-independent swept area.
The per-step work (model, simulation, controller) runs in the Rust core ``cilia._cilia``.
"""

from __future__ import annotations

from cilia._cilia import SimulationError, TipLoop
from cilia._cilia import __version__ as __version__
from cilia.model import Cilium
from cilia.params import CiliumParams
from cilia.simulation import (
    Controller,
    Metrics,
    SimulationResult,
    Trapezoid,
    simulate,
    simulate_batch,
    simulate_external,
)

__all__ = [
    "Cilium",
    "CiliumParams",
    "Controller",
    "Metrics",
    "SimulationError",
    "SimulationResult",
    "TipLoop",
    "Trapezoid",
    "simulate",
    "simulate_batch",
    "simulate_external",
]
