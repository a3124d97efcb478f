"""What a population sweep is: the base cilium, how its parameters spread, the laws, the grid,
and the seeds (issue: manufacturing-yield sweeps).

A sweep draws ``plants`` cilia at each relative ``spread``: plant ``i`` at spread ``s`` is the
base cilium with each swept parameter of each segment multiplied by ``1 + s·w·z`` (normal,
``z ~ N(0, 1)``), ``1 + s·w·u`` (uniform, ``u ~ U(−√3, √3)``: the same standard deviation) or
``exp(s·w·z)`` (log-normal), ``w`` the parameter's weight (1 by default) and the two segments'
draws correlated by the parameter's ``correlation``. The draws of plant ``i`` come from its own
random stream, seeded by ``(seed, i)``: the same plant at every spread (common random numbers,
so yield curves are smooth in the spread) on any machine, in any chunking.

Factors are clipped to ``[0.05, 20]`` so that a wide normal spread cannot make a negative
stiffness; the sampled factors are what the results record.
"""

from __future__ import annotations

import dataclasses
import math
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from cilia.params import CiliumParams

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

PARAMETERS = ("stiffness", "area", "damping", "mass", "length")
"""Parameters a sweep can spread (per segment). ``length`` rebuilds the cilium from the default
cilium's geometry at the drawn lengths (masses, inertias, stiffness, area factors and drag all
follow, :meth:`CiliumParams.default` with ``length``), so it needs the default cilium as the
base; the other factors then scale that cilium."""

DISTRIBUTIONS = ("normal", "uniform", "lognormal")
"""How a parameter's factor is drawn (:class:`Spread`): ``1 + s w z`` (normal), ``1 + s w u``
with ``u ~ U(-√3, √3)`` (uniform, the same standard deviation) or ``exp(s w z)`` (log-normal)."""
LAWS = ("open_loop", "paper", "robust")
"""The laws: the paper's trapezoid, the paper's computed torque sampled at the control period,
and the robust feed-forward + PI (cilia.Controller laws)."""

FACTOR_RANGE = (0.05, 20.0)


@dataclass(frozen=True)
class Spread:
    """How one parameter varies from plant to plant.

    At relative spread ``s`` a segment's factor is ``1 + s·w·z`` (normal), ``1 + s·w·u`` with
    ``u ~ U(−√3, √3)`` (uniform, the same standard deviation) or ``exp(s·w·z)`` (log-normal),
    clipped to ``[0.05, 20]`` so that a wide normal spread cannot make a negative stiffness.

    Parameters
    ----------
    distribution : {'normal', 'uniform', 'lognormal'}, optional
        How the factors are drawn (:data:`DISTRIBUTIONS`). Default ``'normal'``.
    weight : float, optional [-]
        ``w``, the parameter's spread relative to the sweep's, >= 0. Default 1.
    correlation : float, optional [-]
        Correlation of the two segments' draws, in ``[-1, 1]``. Default 0.

    Notes
    -----
    The values are checked when a :class:`SweepSpec` is made, not here.
    """

    distribution: str = "normal"
    weight: float = 1.0
    correlation: float = 0.0

    def factors(self, spread: float, draws: np.ndarray) -> np.ndarray:
        """Per-segment factors for standard-normal ``draws`` at relative ``spread``.

        Parameters
        ----------
        spread : float [-]
            Relative spread ``s`` (the factors' standard deviation at weight 1).
        draws : ndarray, shape (2,) [-]
            Two independent standard-normal draws ``(z1, e)``; segment 2's draw is
            ``correlation · z1 + √(1 − correlation²) · e``.

        Returns
        -------
        ndarray, shape (2,) [-]
            The factors of segments 1 and 2, clipped to ``[0.05, 20]``.
        """
        z1, e = draws
        z2 = self.correlation * z1 + math.sqrt(1.0 - self.correlation**2) * e
        z = np.array([z1, z2])
        s = spread * self.weight
        if self.distribution == "normal":
            f = 1.0 + s * z
        elif self.distribution == "uniform":
            # The normal draws' CDF gives uniforms on (0, 1), scaled to unit variance.
            from scipy.special import ndtr

            f = 1.0 + s * math.sqrt(3.0) * (2.0 * ndtr(z) - 1.0)
        else:
            f = np.exp(s * z)
        return np.clip(f, *FACTOR_RANGE)


@dataclass(frozen=True)
class SweepSpec:
    """A population sweep (TOML or Python).

    Every argument has a default; the values are checked when the spec is made.

    Parameters
    ----------
    base : CiliumParams, optional
        The cilium the population scatters around (and the controllers' model). Default: the
        default cilium (which a ``length`` spread requires).
    parameters : dict of str to Spread, optional
        Which parameters spread and how (keys from :data:`PARAMETERS`). Default: stiffness,
        area and damping, each ``Spread()``.
    spreads : tuple of float, optional [-]
        Relative spreads (standard deviation of the factors for weight 1), each >= 0, no
        repeats. Default ``(0.05, 0.1, 0.2, 0.3)``.
    plants : int, optional
        Plants drawn at each spread (the same draws at every spread), >= 1. Default 1000.
    laws : tuple of str, optional
        From :data:`LAWS`, each at most once. Default: all three.
    frequencies : tuple of float, optional [Hz]
        Beat frequencies (cycles per second), each > 0, no repeats. Default ``(1.0,)``.
    loop_sizes : tuple of float, optional [-]
        Desired loop areas relative to the design loop (area ratios), each > 0, no repeats.
        Default ``(1.0,)``.
    cycles : float, optional [-]
        Simulated cycles per run, > 0; metrics over the last one. Default 4.
    control_period : float, optional [s]
        Controller period, > 0 and <= 0.1 s (the reference integrates at most 0.128 s between
        updates). Default 1e-3.
    record_period : float, optional [s]
        Record period for the metrics, a whole multiple of ``control_period``. Default 2e-3.
    spec_area : float, optional [-]
        The spec: a plant meets it when its swept area over the last cycle is at least this
        fraction of the design loop's area (same sense of travel), > 0. Default 0.9.
    max_saturation : float, optional [s]
        A closed-loop run whose valve stays saturated longer than this stops, and is a row
        with the error ``saturated`` (as :func:`cilia.simulate` does by default with 1 s);
        ``inf`` (default) runs every plant to the end and records its saturation.
    seed : int, optional
        Root seed, >= 0; plant ``i`` draws from its own stream seeded by ``(seed, i)``.
        Default 0.
    chunk : int, optional
        Plants per task (the unit Dask schedules and the results file of one chunk), >= 1.
        Default 1000.
    name : str, optional
        A label for the summary. Default ``'sweep'``.

    Raises
    ------
    ValueError
        For any value out of range (the message names the setting).
    """

    base: CiliumParams = field(default_factory=CiliumParams.default)
    parameters: Mapping[str, Spread] = field(
        default_factory=lambda: {p: Spread() for p in ("stiffness", "area", "damping")}
    )
    spreads: tuple[float, ...] = (0.05, 0.1, 0.2, 0.3)
    plants: int = 1000
    laws: tuple[str, ...] = LAWS
    frequencies: tuple[float, ...] = (1.0,)
    loop_sizes: tuple[float, ...] = (1.0,)
    cycles: float = 4.0
    control_period: float = 1e-3
    record_period: float = 2e-3
    spec_area: float = 0.9
    max_saturation: float = math.inf
    seed: int = 0
    chunk: int = 1000
    name: str = "sweep"

    def __post_init__(self) -> None:
        if not isinstance(self.base, CiliumParams):
            raise ValueError("base must be a cilia.CiliumParams")
        params = dict(self.parameters)
        unknown = sorted(set(params) - set(PARAMETERS))
        if unknown:
            raise ValueError(
                f"parameters: unknown parameter(s) {', '.join(map(repr, unknown))}; "
                f"allowed: {', '.join(PARAMETERS)}"
            )
        if not params:
            raise ValueError(f"parameters: give at least one of {', '.join(PARAMETERS)}")
        for name, s in params.items():
            if not isinstance(s, Spread):
                raise ValueError(f"parameters.{name} must be a cilia.Spread")
            if s.distribution not in DISTRIBUTIONS:
                raise ValueError(
                    f"parameters.{name}.distribution must be one of {', '.join(DISTRIBUTIONS)}, "
                    f"got {s.distribution!r}"
                )
            if not (math.isfinite(s.weight) and s.weight >= 0.0):
                raise ValueError(
                    f"parameters.{name}.weight must be finite and >= 0, got {s.weight}"
                )
            if not (-1.0 <= s.correlation <= 1.0):
                raise ValueError(
                    f"parameters.{name}.correlation must be in [-1, 1], got {s.correlation}"
                )
        if "length" in params and self.base != CiliumParams.default():
            raise ValueError(
                "parameters.length: a length spread rebuilds each plant from the default "
                "cilium's geometry, so base must be the default cilium (leave base out)"
            )
        object.__setattr__(self, "parameters", params)
        object.__setattr__(self, "spreads", _grid(self.spreads, "spreads", minimum=0.0))
        object.__setattr__(self, "frequencies", _grid(self.frequencies, "frequencies"))
        object.__setattr__(self, "loop_sizes", _grid(self.loop_sizes, "loop_sizes"))
        laws = tuple(self.laws)
        if not laws:
            raise ValueError(f"laws: give at least one of {', '.join(LAWS)}")
        bad = [law for law in laws if law not in LAWS]
        if bad:
            raise ValueError(
                f"laws: unknown law(s) {', '.join(map(repr, bad))}; allowed: {', '.join(LAWS)}"
            )
        if len(set(laws)) != len(laws):
            raise ValueError("laws: each law at most once")
        object.__setattr__(self, "laws", laws)
        for name, lo in (("plants", 1), ("chunk", 1)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < lo:
                raise ValueError(f"{name} must be an integer >= {lo}, got {v!r}")
        for name in ("cycles", "control_period", "record_period", "spec_area"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
            object.__setattr__(self, name, float(v))
        ms = self.max_saturation
        if isinstance(ms, bool) or not isinstance(ms, (int, float)) or not ms > 0:
            raise ValueError(f"max_saturation must be > 0 (s; inf for no limit), got {ms!r}")
        object.__setattr__(self, "max_saturation", float(ms))
        if self.control_period > 0.1:
            raise ValueError(
                f"control_period must be <= 0.1 s (the reference integrates at most 0.128 s "
                f"between updates), got {self.control_period}"
            )
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"seed must be an integer >= 0, got {self.seed!r}")
        ratio = self.record_period / self.control_period
        if abs(ratio - round(ratio)) > 1e-9 * ratio or round(ratio) < 1:
            raise ValueError(
                f"record_period must be a whole multiple of control_period "
                f"({self.control_period} s), got {self.record_period}"
            )

    # -- the population ---------------------------------------------------------------------

    def factors(self, spread_index: int, plant: int) -> dict[str, tuple[float, float]]:
        """The per-segment factors of ``plant`` at ``spreads[spread_index]``.

        Parameters
        ----------
        spread_index : int
            Index into :attr:`spreads`.
        plant : int
            Plant index; its draws come from its own stream (the same at every spread).

        Returns
        -------
        dict of str to (float, float) [-]
            For each spread parameter (in :data:`PARAMETERS` order) the factors of segments 1
            and 2.
        """
        draws = _draws(self.seed, plant, len(PARAMETERS))
        s = self.spreads[spread_index]
        out = {}
        for k, name in enumerate(PARAMETERS):
            if name in self.parameters:
                f = self.parameters[name].factors(s, draws[k])
                out[name] = (float(f[0]), float(f[1]))
        return out

    def plant(self, spread_index: int, plant: int) -> CiliumParams:
        """Plant ``plant`` at ``spreads[spread_index]``.

        Parameters
        ----------
        spread_index : int
            Index into :attr:`spreads`.
        plant : int
            Plant index.

        Returns
        -------
        CiliumParams
            The base cilium with the plant's factors applied (:meth:`plant_from`).
        """
        return self.plant_from(self.factors(spread_index, plant), plant)

    def plant_from(self, factors: Mapping[str, tuple[float, float]], plant: int) -> CiliumParams:
        """The base cilium with ``factors`` (from :meth:`factors`) applied.

        A ``length`` factor rebuilds the cilium from the default cilium's geometry at the
        scaled lengths (:meth:`cilia.CiliumParams.default`); a ``mass`` factor scales the body
        mass, the added mass and the rotational inertia together; the other factors scale
        their fields (:meth:`cilia.CiliumParams.scaled`).

        Parameters
        ----------
        factors : mapping of str to (float, float) [-]
            Per-segment factors by parameter name.
        plant : int
            Plant index; it names the rebuilt cilium (``'<name>: plant <plant>'``) when
            ``length`` is among the factors.

        Returns
        -------
        CiliumParams
            The plant.
        """
        factors = dict(factors)
        mass = factors.pop("mass", None)
        length = factors.pop("length", None)
        p = self.base
        if length is not None:
            p = CiliumParams.default(
                length=(p.length[0] * length[0], p.length[1] * length[1]),
                name=f"{self.name}: plant {plant}",
            )
        p = p.scaled(**factors) if factors else p
        if mass is not None:
            # Inertial mass: the body, the fluid it carries and the rotational inertia together.
            p = p.scaled(mass=mass, added_mass=mass, inertia=mass)
        return p

    @property
    def runs(self) -> int:
        """Simulations in the whole sweep.

        The product of the numbers of spreads, plants, laws, frequencies and loop sizes
        (``int``).
        """
        return (
            len(self.spreads)
            * self.plants
            * len(self.laws)
            * len(self.frequencies)
            * len(self.loop_sizes)
        )

    # -- files ------------------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        """Plain values (TOML/JSON-ready); :meth:`from_dict` reads it back.

        Returns
        -------
        dict of str to object
            Every setting, with tuples as lists, ``base`` as the cilium's own dict and each
            spread as a dict of ``distribution``, ``weight`` and ``correlation``.
        """
        out: dict[str, Any] = {
            f.name: getattr(self, f.name)
            for f in dataclasses.fields(self)
            if f.name not in ("base", "parameters")
        }
        for k in ("spreads", "laws", "frequencies", "loop_sizes"):
            out[k] = list(out[k])
        out["base"] = self.base.to_dict()
        out["parameters"] = {k: dataclasses.asdict(v) for k, v in self.parameters.items()}
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], root: Path | None = None) -> SweepSpec:
        """From :meth:`to_dict`'s form or a TOML table.

        Parameters
        ----------
        data : mapping of str to object
            The settings. ``base`` is a table of cilium parameters, a TOML file path (relative
            to ``root``) or absent (the default cilium); each entry of ``parameters`` is a
            distribution name or a table of ``distribution``, ``weight`` and ``correlation``.
        root : Path or None, optional
            Folder a relative ``base`` path is taken from. Default None: the current folder.

        Returns
        -------
        SweepSpec
            The sweep.

        Raises
        ------
        ValueError
            For unknown settings or keys, values of the wrong kind, or values out of range.
        """
        d = dict(data)
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(
                f"unknown sweep setting(s) {', '.join(map(repr, unknown))}; "
                f"allowed: {', '.join(sorted(known))}"
            )
        base = d.pop("base", None)
        if base is None:
            d["base"] = CiliumParams.default()
        elif isinstance(base, str):
            path = Path(base) if root is None else root / base
            d["base"] = CiliumParams.load(path)
        elif isinstance(base, Mapping):
            d["base"] = CiliumParams.from_dict(base)
        else:
            raise ValueError("base must be a table of cilium parameters or a TOML file path")
        if "parameters" in d:
            params = d["parameters"]
            if not isinstance(params, Mapping):
                raise ValueError("parameters must be a table of parameter = {distribution...}")
            spreads = {}
            for name, s in params.items():
                if isinstance(s, str):
                    s = {"distribution": s}
                if not isinstance(s, Mapping):
                    raise ValueError(f"parameters.{name} must be a distribution name or a table")
                extra = sorted(set(s) - {"distribution", "weight", "correlation"})
                if extra:
                    raise ValueError(
                        f"parameters.{name}: unknown key(s) {', '.join(map(repr, extra))}; "
                        "allowed: distribution, weight, correlation"
                    )
                spreads[name] = Spread(
                    str(s.get("distribution", "normal")),
                    _float(s.get("weight", 1.0), f"parameters.{name}.weight"),
                    _float(s.get("correlation", 0.0), f"parameters.{name}.correlation"),
                )
            d["parameters"] = spreads
        for k in ("spreads", "laws", "frequencies", "loop_sizes"):
            if k in d:
                if isinstance(d[k], (str, bytes)) or not isinstance(d[k], Sequence):
                    raise ValueError(f"{k} must be a list")
                d[k] = tuple(d[k])
        return cls(**d)

    @classmethod
    def load(cls, path: str | Path) -> SweepSpec:
        """Reads a sweep from a TOML file (see ``examples/sweep.toml``).

        Parameters
        ----------
        path : str or Path
            The TOML file; a relative ``base`` path in it is taken from the file's folder.

        Returns
        -------
        SweepSpec
            The sweep (:meth:`from_dict`).

        Raises
        ------
        ValueError
            If the file does not exist, is not valid TOML, or holds an invalid sweep.
        """
        p = Path(path)
        try:
            data = tomllib.loads(p.read_text("utf-8"))
        except FileNotFoundError:
            raise ValueError(f"sweep spec {str(p)!r} does not exist") from None
        except tomllib.TOMLDecodeError as e:
            raise ValueError(f"sweep spec {str(p)!r} is not valid TOML: {e}") from None
        return cls.from_dict(data, root=p.parent)


def _float(v: Any, name: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ValueError(f"{name} must be a number, got {v!r}")
    return float(v)


def _grid(values: Any, name: str, minimum: float | None = None) -> tuple[float, ...]:
    try:
        out = tuple(float(v) for v in values)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a list of numbers, got {values!r}") from None
    if not out:
        raise ValueError(f"{name} is empty: give at least one value")
    for v in out:
        ok = math.isfinite(v) and (v >= minimum if minimum is not None else v > 0)
        if not ok:
            bound = f">= {minimum}" if minimum is not None else "> 0"
            raise ValueError(f"{name} must be finite and {bound}, got {v}")
    if len(set(out)) != len(out):
        raise ValueError(f"{name} has repeated values: {list(out)}")
    return out


def _draws(seed: int, plant: int, parameters: int) -> np.ndarray:
    """Standard-normal draws ``(parameters, 2)`` of one plant: its own stream, seeded by
    ``(seed, plant)``, so it is the same whatever else is drawn."""
    rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence([seed, plant])))
    return rng.standard_normal((parameters, 2))
