"""The cilium's parameters: an immutable, validated object, loadable from and savable to TOML.

Field names, units and ranges are those of the Rust core's ``CiliumParams`` (SI units; the
generalized coordinates are curvatures in 1/m, DESIGN.md §2). Validation is done by the core,
so Python and Rust can never disagree on what is valid.
"""

from __future__ import annotations

import dataclasses
import sys
from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import tomli_w

from cilia import _cilia
from cilia._check import number, numbers_of
from cilia._io import atomic_write_bytes

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised only on Python < 3.11
    import tomli as tomllib

Pair = tuple[float, float]

_PAIR_FIELDS = (
    "length",
    "mass",
    "added_mass",
    "inertia",
    "stiffness",
    "area",
    "pressure_min",
    "pressure_max",
    "gravity",
)
_SCALAR_FIELDS = ("drag_coefficient", "body_density", "fluid_density")


def _pair(name: str, value: Any) -> Pair:
    items = numbers_of(value, 2, name, "numbers (one per segment)")
    return (items[0], items[1])


def _scalar(name: str, value: Any) -> float:
    return number(value, name)


def _damping(value: Any) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    what = "two rows [d0, d2, d4] (one per segment)"
    if isinstance(value, (str, bytes)) or not hasattr(value, "__iter__"):
        raise ValueError(f"damping must be {what}, got {value!r}")
    rows = list(value)
    if len(rows) != 2:
        raise ValueError(f"damping must be {what}, got {len(rows)} rows")
    return (
        numbers_of(rows[0], 3, "damping[0]"),  # type: ignore[return-value]
        numbers_of(rows[1], 3, "damping[1]"),
    )


@dataclass(frozen=True)
class CiliumParams:
    """Parameters of a two-segment PCC cilium (eq. (1) of the paper).

    Segment 1 is the base. Field names, units and ranges are those of the Rust core's
    ``CiliumParams``, and the core validates them, so Python and Rust can never disagree on what
    is valid. The generalized coordinates are the curvatures ``q_i`` in 1/m (DESIGN.md §2), so
    generalized forces are in N m^2: that fixes the units of the stiffness, area factors and
    damping below.

    Parameters
    ----------
    length : (float, float) [m]
        Segment lengths ``L_i``, > 0.
    mass, added_mass : (float, float) [kg]
        Body mass (> 0) and fluid added mass (>= 0) lumped at each arc's centre of mass.
    inertia : (float, float) [kg m^2]
        Rotational inertia about each arc's centre of mass, >= 0.
    stiffness : (float, float) [N m^3]
        Bending stiffness ``k_i`` in curvature coordinates (elastic force ``k_i q_i`` in
        N m^2), > 0.
    area : (float, float) [m^4]
        Area factors ``a_i``: generalized force per unit pressure (N m^2 per Pa), > 0.
    damping : ((float, float, float), (float, float, float)) [N s m^3, N s m^5, N s m^7]
        One row ``(d0, d2, d4)`` per segment of the paper's diagonal damping
        ``d_i(q) = d0 + d2 q^2 + d4 q^4`` (eq. 2), > 0 over the operating range
        ``|q| <= 1.5 a P_max / k``.
    drag_coefficient : float [N s/m^2]
        Resistive-force drag per unit length ``d``, >= 0.
    pressure_min, pressure_max : (float, float) [Pa]
        Valve limits (gauge); ``pressure_max > pressure_min``.
    gravity : (float, float), optional [m/s^2]
        Gravitational acceleration in the base frame; zero disables it. Default ``(0.0, 0.0)``.
    body_density, fluid_density : float, optional [kg/m^3]
        Densities for buoyancy. Defaults 1030.0 and 1261.0.
    damping_model : {'diagonal', 'full_drag'}, optional
        ``'diagonal'`` uses ``damping``; ``'full_drag'`` the coupled ``d ∫ J_sᵀ J_s ds``.
        Default ``'diagonal'``.
    name : str, optional
        A label for reports (not compared by ``==``). Default ``''``.

    Raises
    ------
    ValueError
        If a field has the wrong number of values, is not a real number or is outside its
        allowed range (the message names the field).
    """

    length: Pair
    mass: Pair
    added_mass: Pair
    inertia: Pair
    stiffness: Pair
    area: Pair
    damping: tuple[tuple[float, float, float], tuple[float, float, float]]
    drag_coefficient: float
    pressure_min: Pair
    pressure_max: Pair
    gravity: Pair = (0.0, 0.0)
    body_density: float = 1030.0
    fluid_density: float = 1261.0
    damping_model: str = "diagonal"
    name: str = field(default="", compare=False)

    def __post_init__(self) -> None:
        for f in _PAIR_FIELDS:
            object.__setattr__(self, f, _pair(f, getattr(self, f)))
        for f in _SCALAR_FIELDS:
            object.__setattr__(self, f, _scalar(f, getattr(self, f)))
        object.__setattr__(self, "damping", _damping(self.damping))
        if self.damping_model not in ("diagonal", "full_drag"):
            raise ValueError(
                f"damping_model must be 'diagonal' or 'full_drag', not {self.damping_model!r}"
            )
        object.__setattr__(self, "name", str(self.name))
        _cilia.validate_params(self.to_dict())

    @classmethod
    def default(cls, **overrides: Any) -> CiliumParams:
        """The shipped default cilium (``cilia/data/default_cilium.toml``), with overrides.

        The default is an assumption (the paper does not give its cilium's dimensions); the
        TOML file states how each number was chosen (DESIGN.md §9).

        Overriding ``length`` rescales consistently: masses, added masses, inertias, stiffness,
        area factors, drag and damping are recomputed by :meth:`from_geometry` from the default
        cilium's cross-section, materials and cavity (``CiliumGeometry()`` with that length),
        instead of keeping the 3/5-mm cilium's values. Other overrides replace fields as given.

        Parameters
        ----------
        **overrides
            Fields to replace, by name, in the units of :class:`CiliumParams` (e.g.
            ``length=(4e-3, 6e-3)`` in m). With ``length``, ``damping_model`` and ``name`` are
            passed to :meth:`from_geometry` and the other overrides applied to its result.

        Returns
        -------
        CiliumParams
            The default cilium with the overrides applied.

        Raises
        ------
        ValueError
            For an unknown field or an invalid value.
        """
        if "length" in overrides:
            from cilia.geometry import CiliumGeometry

            geometry = CiliumGeometry(length=overrides.pop("length"))
            base = cls.from_geometry(
                geometry,
                damping_model=overrides.pop("damping_model", "diagonal"),
                name=overrides.pop("name", "cilia default cilium (assumed), rescaled"),
            )
            return base.replace(**overrides) if overrides else base
        text = resources.files("cilia").joinpath("data/default_cilium.toml").read_text("utf-8")
        base = cls.from_dict(tomllib.loads(text))
        return base.replace(**overrides) if overrides else base

    @classmethod
    def from_geometry(
        cls,
        geometry: Any = None,
        *,
        damping_model: str = "diagonal",
        name: str | None = None,
    ) -> CiliumParams:
        """The PCC model prior of a cilium from its geometry and materials.

        From the same inputs as the Cosserat-rod plant (:class:`cilia.CiliumGeometry`), the
        physically consistent lumped parameters (DESIGN.md §4-5, §9):

        * ``mass_i = ρ_body π r² L_i``; ``added_mass_i = ρ_fluid π r² L_i`` (the fluid a
          cylinder carries when it moves sideways: inertia without weight);
        * ``inertia_i = (m_i + m_added,i) L_i²/12 + m_i r²/4`` about each arc's centre of mass;
        * ``drag_coefficient = C_N`` of slender-body theory for the whole cilium
          (:meth:`CiliumGeometry.drag_coefficients`);
        * ``stiffness_i = E_i I L_i`` and ``area_i = m_i L_i`` (the uniform moment ``m_i P_i``
          in curvature coordinates);
        * ``damping``: the paper's diagonal polynomial (eq. 2) fitted to the diagonal of the
          full drag matrix over ``|q_i| <= 1.5 a_i P_max,i / k_i``.

        Parameters
        ----------
        geometry : CiliumGeometry, optional
            The cilium's geometry and materials. Default: the shipped default cilium's geometry,
            ``CiliumGeometry()``.
        damping_model : {'diagonal', 'full_drag'}, optional
            Which damping the model uses. Default ``'diagonal'``.
        name : str, optional
            A label. Default: the geometry's name.

        Returns
        -------
        CiliumParams
            The lumped parameters; pressure limits, gravity and densities are the geometry's.

        Raises
        ------
        ValueError
            If ``geometry`` is not a :class:`cilia.CiliumGeometry`.
        """
        from cilia.geometry import CiliumGeometry

        g = CiliumGeometry() if geometry is None else geometry
        if not isinstance(g, CiliumGeometry):
            raise ValueError(f"geometry must be a cilia.CiliumGeometry, got {type(g).__name__}")
        area = g.section_area
        mass = tuple(g.body_density * area * length for length in g.length)
        added = tuple(g.fluid_density * area * length for length in g.length)
        inertia = tuple(
            (mass[i] + added[i]) * g.length[i] ** 2 / 12.0 + mass[i] * g.radius**2 / 4.0
            for i in range(2)
        )
        ei = g.bending_stiffness
        stiffness = tuple(ei[i] * g.length[i] for i in range(2))
        area_factor = tuple(g.area_moment[i] * g.length[i] for i in range(2))
        drag = g.drag_coefficients()[0]
        reach = [
            1.5
            * area_factor[i]
            * max(abs(g.pressure_max[i]), abs(g.pressure_min[i]))
            / stiffness[i]
            for i in range(2)
        ]
        damping = _cilia.fit_diagonal_damping(list(g.length), drag, reach)
        return cls(
            length=g.length,
            mass=mass,
            added_mass=added,
            inertia=inertia,
            stiffness=stiffness,
            area=area_factor,
            damping=damping,
            drag_coefficient=drag,
            pressure_min=g.pressure_min,
            pressure_max=g.pressure_max,
            gravity=g.gravity,
            body_density=g.body_density,
            fluid_density=g.fluid_density,
            damping_model=damping_model,
            name=g.name if name is None else name,
        )

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> CiliumParams:
        """Builds parameters from a mapping; unknown keys raise ``ValueError`` naming them.

        Parameters
        ----------
        data : mapping of str to Any
            Field names to values in the units of :class:`CiliumParams`, as :meth:`to_dict` returns
            them or a TOML file holds them. Fields with a default may be omitted.

        Returns
        -------
        CiliumParams
            The validated parameters.

        Raises
        ------
        ValueError
            For unknown or missing fields (named in the message) or an invalid value.
        """
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(
                f"unknown cilium parameter(s) {', '.join(map(repr, unknown))}; "
                f"known: {', '.join(sorted(known))}"
            )
        missing = sorted(
            f.name
            for f in dataclasses.fields(cls)
            if f.name not in data and f.default is dataclasses.MISSING
        )
        if missing:
            raise ValueError(f"missing cilium parameter(s) {', '.join(map(repr, missing))}")
        return cls(**dict(data))

    def to_dict(self) -> dict[str, Any]:
        """The parameters as plain Python values (what the core and the TOML file hold).

        Returns
        -------
        dict of str to Any
            Every field by name, in the units of :class:`CiliumParams`; per-segment pairs and the
            damping rows as lists.
        """
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        d["damping"] = [list(r) for r in self.damping]
        for f in _PAIR_FIELDS:
            d[f] = list(d[f])
        return d

    def replace(self, **overrides: Any) -> CiliumParams:
        """A copy with some fields replaced (validated like any other).

        Parameters
        ----------
        **overrides
            New field values by name, in the units of :class:`CiliumParams`.

        Returns
        -------
        CiliumParams
            The copy.

        Raises
        ------
        ValueError
            For an unknown field (named in the message) or an invalid value.
        """
        known = {f.name for f in dataclasses.fields(self)}
        unknown = sorted(set(overrides) - known)
        if unknown:
            raise ValueError(f"unknown cilium parameter(s) {', '.join(map(repr, unknown))}")
        return dataclasses.replace(self, **overrides)

    def scaled(self, **factors: float | tuple[float, float]) -> CiliumParams:
        """A copy with per-segment fields multiplied by factors (for parameter-error studies).

        For example ``p.scaled(stiffness=(1.2, 0.9), damping=1.3)``.

        Parameters
        ----------
        **factors : float or (float, float) [-]
            Factor per field name: one number for both segments or one per segment. For
            ``damping`` a segment's factor multiplies its whole row ``(d0, d2, d4)``; for a scalar
            field (``drag_coefficient``, ``body_density``, ``fluid_density``) the first factor is
            used.

        Returns
        -------
        CiliumParams
            The scaled copy (validated like any other).

        Raises
        ------
        ValueError
            For a field that cannot be scaled (``name``, ``damping_model``, unknown names), a bad
            factor or an invalid result.
        """
        out: dict[str, Any] = {}
        for name, factor in factors.items():
            f = (factor, factor) if not hasattr(factor, "__iter__") else factor
            f = _pair(f"factor for {name}", f)
            if name == "damping":
                out[name] = tuple(tuple(v * f[i] for v in self.damping[i]) for i in range(2))
            elif name in _PAIR_FIELDS:
                value = getattr(self, name)
                out[name] = (value[0] * f[0], value[1] * f[1])
            elif name in _SCALAR_FIELDS:
                out[name] = getattr(self, name) * f[0]
            else:
                raise ValueError(f"cannot scale cilium parameter {name!r}")
        return self.replace(**out)

    @classmethod
    def load(cls, path: str | Path) -> CiliumParams:
        """Reads parameters from a TOML file.

        Parameters
        ----------
        path : str or Path
            The TOML file, e.g. one written by :meth:`save`.

        Returns
        -------
        CiliumParams
            The validated parameters.

        Raises
        ------
        ValueError
            If the file is a folder, does not exist, cannot be read, is not UTF-8 text or not
            valid TOML, or its fields are unknown, missing or invalid.
        """
        p = Path(path)
        if p.is_dir():
            raise ValueError(f"parameter file {p} is a folder, not a TOML file")
        try:
            data = tomllib.loads(p.read_text("utf-8"))
        except FileNotFoundError:
            raise ValueError(f"parameter file {p} does not exist") from None
        except UnicodeDecodeError:
            raise ValueError(f"parameter file {p} is not UTF-8 text (binary data?)") from None
        except OSError as e:
            raise ValueError(f"parameter file {p} cannot be read: {e.strerror}") from None
        except tomllib.TOMLDecodeError as e:
            raise ValueError(f"parameter file {p} is not valid TOML: {e}") from None
        return cls.from_dict(data)

    def save(self, path: str | Path) -> Path:
        """Writes the parameters as TOML (atomically: a reader never sees a partial file).

        The file starts with a comment stating the units (SI, curvatures in 1/m) and the meaning of
        the damping rows, and loads back with :meth:`load`.

        Parameters
        ----------
        path : str or Path
            Where to write the file.

        Returns
        -------
        Path
            The path written.
        """
        p = Path(path)
        header = (
            "# cilia cilium parameters (SI units; curvatures in 1/m).\n"
            "# damping rows are [d0, d2, d4] of d_i(q) = d0 + d2 q^2 + d4 q^4.\n"
        )
        body = tomli_w.dumps(self.to_dict())
        atomic_write_bytes(p, (header + body).encode("utf-8"))
        return p

    @property
    def total_length(self) -> float:
        """Total length of the cilium.

        ``L1 + L2``, in m.
        """
        return self.length[0] + self.length[1]

    def static_curvature(self, pressure: tuple[float, float]) -> tuple[float, float]:
        """Quasi-static curvature ``a_i P_i / k_i`` reached at a constant pressure.

        Parameters
        ----------
        pressure : (float, float) [Pa]
            Gauge pressure per segment.

        Returns
        -------
        (float, float) [1/m]
            The curvature of each segment where ``K q = A P`` (gravity is ignored).

        Raises
        ------
        ValueError
            If ``pressure`` is not two real numbers.
        """
        p = _pair("pressure", pressure)
        return (
            self.area[0] * p[0] / self.stiffness[0],
            self.area[1] * p[1] / self.stiffness[1],
        )
