"""A cilium described by what a lab knows about it: geometry, materials, fluid and valves.

One description feeds both sides of the sim-to-real question (DESIGN.md §10): the PCC model
prior :meth:`cilia.CiliumParams.from_geometry` and the Cosserat-rod plant
:class:`cilia.plants.RodCilium`. SI units throughout.

The actuation is an internal bending moment ``m_i P_i`` applied uniformly along segment ``i``
(the pressure in an eccentric cavity of area ``A_c`` at eccentricity ``e`` gives
``m = A_c e``), so segment ``i`` alone bends to the curvature ``m_i P_i / (E_i I)``. In the PCC
model's generalized forces (curvature coordinates) that is ``k_i = E_i I L_i`` and
``a_i = m_i L_i``: ``K q = A P`` gives the same curvature.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from cilia import _check

__all__ = ["CiliumGeometry"]

Pair = tuple[float, float]


def _pair(name: str, value: Any, *, positive: bool = True, unit: str = "") -> Pair:
    try:
        if isinstance(value, (str, bytes)) or any(isinstance(v, (bool, complex)) for v in value):
            raise TypeError
        items = tuple(float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(
            f"{name} must be two numbers (one per segment){unit}, got {value!r}"
        ) from None
    if len(items) != 2:
        raise ValueError(f"{name} must be two numbers (one per segment), got {len(items)}")
    if not all(math.isfinite(v) for v in items):
        raise ValueError(f"{name} must be finite{unit}, got {items}")
    if positive and not all(v > 0 for v in items):
        raise ValueError(f"{name} must be > 0{unit}, got {items}")
    return (items[0], items[1])


@dataclass(frozen=True)
class CiliumGeometry:
    """Geometry and materials of a two-segment soft pneumatic cilium (segment 1 at the base).

    The defaults are the shipped default cilium (an assumption, DESIGN.md §9; see
    ``cilia/data/default_cilium.toml`` for how each number was chosen):
    ``CiliumParams.from_geometry(CiliumGeometry())`` equals ``CiliumParams.default()``.

    Parameters
    ----------
    length : (float, float), optional [m]
        Segment lengths ``L_i``, > 0. Default ``(3.0e-3, 5.0e-3)``.
    radius : float, optional [m]
        Radius of the round cross-section, > 0 and at most a quarter of the shorter segment
        (slender-body drag and beam theory need a slender cilium). Default ``0.5e-3``.
    youngs_modulus : (float, float), optional [Pa]
        Effective bending modulus ``E_i`` of each segment for a solid section, > 0: the
        bending stiffness is ``E_i I`` with ``I = π r⁴/4``. The cavity makes it softer than
        the wall material. Default: 0.38 / 0.09 MPa, the ``E_i = k_i / (I L_i)`` of the default
        cilium's stiffness (80 / 40 ms viscous time constants).
    wall_modulus : float, optional [Pa]
        Young's modulus of the wall material, > 0, for stretching and shear (Poisson ratio
        1/2); PDMS is ~1.5 MPa. The PCC model has no stretch or shear. Default ``1.5e6``.
    area_moment : (float, float), optional [m^3]
        Bending moment per unit pressure ``m_i``, > 0: cavity area times eccentricity.
        Default: ``m_i = a_i / L_i`` of the default cilium, with which 120 / 140 kPa bend each
        segment by 110 degrees.
    body_density, fluid_density : float, optional [kg/m^3]
        Densities of the cilium and the fluid, > 0. Defaults 1030.0 (PDMS) and 1261.0
        (glycerol).
    viscosity : float, optional [Pa s]
        Dynamic viscosity of the fluid, > 0. Default 1.412 (glycerol).
    pressure_min, pressure_max : (float, float), optional [Pa]
        Valve limits (gauge), ``pressure_max > pressure_min``. Defaults ``(0.0, 0.0)`` and
        ``(120.0e3, 140.0e3)``.
    gravity : (float, float), optional [m/s^2]
        Gravitational acceleration in the base frame; zero disables it. Default ``(0.0, 0.0)``.
    name : str, optional
        A label (not compared by ``==``). Default ``''``.

    Raises
    ------
    ValueError
        If a value is not finite, not positive where it must be, the radius is too large for
        a slender cilium, or ``pressure_max <= pressure_min`` for a segment.
    """

    length: Pair = (3.0e-3, 5.0e-3)
    radius: float = 0.5e-3
    # E_i = k_i / (I L_i) of the default cilium's stiffness (80 / 40 ms viscous time constants).
    youngs_modulus: Pair = (380101.3893211291, 86292.54207254114)
    wall_modulus: float = 1.5e6
    # m_i = a_i / L_i of the default cilium: 120 / 140 kPa bend each segment by 110 degrees.
    area_moment: Pair = (9.950316790592198e-11, 1.1617566695465957e-11)
    body_density: float = 1030.0
    fluid_density: float = 1261.0
    viscosity: float = 1.412
    pressure_min: Pair = (0.0, 0.0)
    pressure_max: Pair = (120.0e3, 140.0e3)
    gravity: Pair = (0.0, 0.0)
    name: str = dataclasses.field(default="", compare=False)

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "length", _pair("length", self.length, unit=" (m)"))
        set_(self, "radius", _check.positive(self.radius, "radius", "m"))
        if self.radius > 0.25 * min(self.length):
            raise ValueError(
                f"radius must be at most a quarter of the shorter segment "
                f"({0.25 * min(self.length):.3g} m) for a slender cilium, got {self.radius}"
            )
        set_(self, "youngs_modulus", _pair("youngs_modulus", self.youngs_modulus, unit=" (Pa)"))
        set_(self, "wall_modulus", _check.positive(self.wall_modulus, "wall_modulus", "Pa"))
        set_(self, "area_moment", _pair("area_moment", self.area_moment, unit=" (m^3)"))
        for name in ("body_density", "fluid_density"):
            set_(self, name, _check.positive(getattr(self, name), name, "kg/m^3"))
        set_(self, "viscosity", _check.positive(self.viscosity, "viscosity", "Pa s"))
        set_(self, "pressure_min", _pair("pressure_min", self.pressure_min, positive=False))
        set_(self, "pressure_max", _pair("pressure_max", self.pressure_max, positive=False))
        if not all(hi > lo for lo, hi in zip(self.pressure_min, self.pressure_max, strict=True)):
            raise ValueError(
                f"pressure_max must exceed pressure_min per segment, got {self.pressure_max} "
                f"and {self.pressure_min}"
            )
        set_(self, "gravity", _pair("gravity", self.gravity, positive=False))
        set_(self, "name", str(self.name))

    def replace(self, **changes: Any) -> CiliumGeometry:
        """A copy with some fields replaced (validated like any other).

        Parameters
        ----------
        **changes
            New field values by name, in the units of :class:`CiliumGeometry`.

        Returns
        -------
        CiliumGeometry
            The copy.

        Raises
        ------
        ValueError
            For an invalid value (an unknown field name raises ``TypeError``).
        """
        return dataclasses.replace(self, **changes)

    @property
    def total_length(self) -> float:
        """Total length of the cilium.

        ``L1 + L2``, in m.
        """
        return self.length[0] + self.length[1]

    @property
    def section_area(self) -> float:
        """Cross-section area.

        ``π r²``, in m².
        """
        return math.pi * self.radius**2

    @property
    def second_moment(self) -> float:
        """Second moment of area of the cross-section.

        ``I = π r⁴/4``, in m⁴.
        """
        return 0.25 * math.pi * self.radius**4

    @property
    def bending_stiffness(self) -> Pair:
        """Bending stiffness of each segment.

        ``(E_1 I, E_2 I)``, in N·m².
        """
        i = self.second_moment
        return (self.youngs_modulus[0] * i, self.youngs_modulus[1] * i)

    def drag_coefficients(self) -> Pair:
        """Resistive-force coefficients ``(C_N, C_T)`` per unit length.

        Slender-body theory for a cylinder of length ``L = L1 + L2`` and radius ``r`` at low
        Reynolds number: ``C_N = 4πμ/(ln(L/r) + 1/2)`` (the PCC model's isotropic ``d``,
        DESIGN.md §5) and ``C_T = 2πμ/(ln(L/r) − 1/2)``. Their ratio tends to 2 for very slender
        rods; for the default cilium (``L/r = 16``) it is 1.39.

        Returns
        -------
        c_n : float [N s/m^2]
            Normal coefficient ``C_N``.
        c_t : float [N s/m^2]
            Tangential coefficient ``C_T``.
        """
        log = math.log(self.total_length / self.radius)
        mu = self.viscosity
        return (4.0 * math.pi * mu / (log + 0.5), 2.0 * math.pi * mu / (log - 0.5))

    def static_curvature(self, pressure: tuple[float, float]) -> Pair:
        """Curvature each segment reaches under a constant pressure, without gravity.

        The closed-form uniform-moment arc: ``m_i P_i / (E_i I)``.

        Parameters
        ----------
        pressure : (float, float) [Pa]
            Gauge pressure per segment.

        Returns
        -------
        (float, float) [1/m]
            Curvature ``m_i P_i / (E_i I)`` of each segment.

        Raises
        ------
        ValueError
            If ``pressure`` is not two finite numbers.
        """
        p = _pair("pressure", pressure, positive=False)
        ei = self.bending_stiffness
        return (self.area_moment[0] * p[0] / ei[0], self.area_moment[1] * p[1] / ei[1])
