"""Plants cilia can close its loop on, all behind one protocol (:mod:`cilia.plants.protocol`):

* :class:`ModelPlant` — the built-in PCC model (what the controller was designed from);
* :class:`RodCilium` — a Cosserat-rod cilium in a viscous fluid (PyElastica; the
  ``cilia[rod]`` extra): a cilium that is *not* the model (DESIGN.md §10);
* a real rig: any object with ``reset()`` and ``step(pressure, dt)`` returning a
  :class:`Measurement`.
"""

from __future__ import annotations

from cilia.plants.model import ModelPlant
from cilia.plants.protocol import Measurement, Plant, as_measurement
from cilia.plants.rod import RodCilium, RodDiverged

__all__ = ["Measurement", "ModelPlant", "Plant", "RodCilium", "RodDiverged", "as_measurement"]
