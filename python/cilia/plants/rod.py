"""A cilium that is not the model: a two-segment Cosserat rod in a viscous fluid (PyElastica).

The PCC model (eq. 1) keeps one curvature per segment and a lumped mass; a real cilium is a
continuum whose higher bending modes relax within a millisecond (DESIGN.md §10). This plant is
that continuum, built on PyElastica (Gazzola et al.'s Cosserat-rod simulator; install with
``pip install 'cilia[rod]'``), from the same :class:`~cilia.CiliumGeometry` that
:meth:`cilia.CiliumParams.from_geometry` turns into a model prior:

* **Rod.** Clamped at the base (one extra, rigid element inside the holder is fixed), bending
  stiffness ``E_i I`` per segment (each Voronoi domain's stiffness is the series, harmonic,
  mean of its two half-elements), stretch and shear from the wall material's modulus
  (Poisson ratio 1/2), mass from the body density plus the fluid's added mass ``ρ_f π r²``
  (applied isotropically: at Re ≪ 1 inertia barely matters, so its direction does not either).
* **Actuation.** A uniform internal moment ``m_i P_i`` along segment ``i``: the rest curvature
  of segment ``i`` is ``m_i P_i / (E_i I)``, so that without loads the rod settles exactly on
  the closed-form arc. At the base and at the junction the Voronoi domain straddles two
  regions; its rest curvature is the length-weighted mean of both sides (0 in the holder), so
  that every segment's total bend is exact.
* **Fluid.** Resistive-force drag per unit length ``−C_N v_n − C_T v_t`` with the slender-body
  coefficients of :meth:`~cilia.CiliumGeometry.drag_coefficients` (``C_N/C_T`` = 1.39 for the
  default cilium, → 2 for very slender rods), the Stokes torque ``−4πμr² ω₃`` per unit length
  on spin about the rod's axis, a weak damper (200 1/s) of the shear mode about the
  transverse axes, and buoyant gravity ``(ρ_b − ρ_f) A g``.
* **Camera.** Each step returns what a camera would: the curvatures fitted by
  :func:`cilia.video.fit_segments` (``cilia extract``'s margins, with the sequential pose fit,
  ``ExtractionSettings(joint=False)``: the definition every rod result in the README was
  measured with; video's default is now the joint fit) to the centreline, sampled every
  25 µm on cubic splines through the rod's nodes (one per segment), and the rod's real tip.

**Cost.** PyElastica's explicit position-Verlet needs a step below the bending and axial wave
limits, ``dt ≈ 0.7 min(dx²/(2√(EI/ρA)), dx/√(E_w/ρ))``: 6.8 µs at the default 32 elements,
about 3–5 wall seconds per simulated second on one core (README, "Benchmarks").

**Speed-up (explicit option).** ``inertia_scale = s > 1`` multiplies every mass and inertia by
``s``, which raises the stable step by ``√s``. The inertial time ``m/C_N`` (0.33 ms here) is
then ``s`` times longer; below ~``0.1 ×`` the control period it leaves the closed loop
unchanged (``tests/python/test_rod.py`` measures the change of the closed-loop metrics).
"""

from __future__ import annotations

import logging
import math
from contextlib import contextmanager
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.interpolate import CubicSpline

from cilia.geometry import CiliumGeometry
from cilia.plants.protocol import Measurement

__all__ = ["RodCilium", "RodDiverged"]

Array = NDArray[np.float64]


class RodDiverged(RuntimeError):
    """The rod's state became non-finite or absurd (a step too large for its stiffness)."""


def _elastica():
    try:
        import elastica
        import numba
    except ImportError as e:  # pragma: no cover - exercised only without the extra
        raise ImportError(
            "the Cosserat-rod plant needs PyElastica: pip install 'cilia[rod]'"
        ) from e
    return elastica, numba


@contextmanager
def _quiet_root_logger():
    # PyElastica warns on the root logger that a mm-scale rod's inertia is "smaller than
    # tolerance"; that is the physics of a cilium, not a problem.
    root = logging.getLogger()
    level = root.level
    root.setLevel(logging.ERROR)
    try:
        yield
    finally:
        root.setLevel(level)


_FORCES = None

# Decay rate (1/s) of the rod's shear mode under the transverse rotational damper.
_SHEAR_MODE_DECAY = 200.0


def _fluid_forces():
    """The resistive-force drag and buoyant gravity kernel, compiled once per process."""
    global _FORCES
    if _FORCES is None:
        _, numba = _elastica()

        @numba.njit(cache=True)
        def forces(position, velocity, out, c_normal, c_tangent, weight, gx, gy):
            n = position.shape[1]
            for i in range(n):
                a = i - 1 if i > 0 else 0
                b = i + 1 if i < n - 1 else n - 1
                tx = position[0, b] - position[0, a]
                ty = position[1, b] - position[1, a]
                tz = position[2, b] - position[2, a]
                norm = math.sqrt(tx * tx + ty * ty + tz * tz)
                tx /= norm
                ty /= norm
                tz /= norm
                # The node's share of the centreline: half of each adjacent element.
                w = 0.0
                if i > 0:
                    dx = position[0, i] - position[0, i - 1]
                    dy = position[1, i] - position[1, i - 1]
                    dz = position[2, i] - position[2, i - 1]
                    w += 0.5 * math.sqrt(dx * dx + dy * dy + dz * dz)
                if i < n - 1:
                    dx = position[0, i + 1] - position[0, i]
                    dy = position[1, i + 1] - position[1, i]
                    dz = position[2, i + 1] - position[2, i]
                    w += 0.5 * math.sqrt(dx * dx + dy * dy + dz * dz)
                vx, vy, vz = velocity[0, i], velocity[1, i], velocity[2, i]
                vt = vx * tx + vy * ty + vz * tz
                out[0, i] -= w * (c_normal * (vx - vt * tx) + c_tangent * vt * tx)
                out[1, i] -= w * (c_normal * (vy - vt * ty) + c_tangent * vt * ty)
                out[2, i] -= w * (c_normal * (vz - vt * tz) + c_tangent * vt * tz)
                # Buoyant gravity on the node's share of the volume.
                out[0, i] += weight[i] * gx
                out[1, i] += weight[i] * gy

        _FORCES = forces
    return _FORCES


class RodCilium:
    """The Cosserat-rod cilium as an external plant (``reset()``/``step(P, dt)``).

    Parameters
    ----------
    geometry : CiliumGeometry or None, optional
        Geometry, materials, fluid and valves. Default: the shipped default cilium's.
    elements : tuple of int, optional
        Rod elements per segment ``(n1, n2)``, each >= 4 and at most 400 in all. Default
        ``(12, 20)``: 0.25-mm elements on the default cilium.
    inertia_scale : float, optional [-]
        Multiplies every mass and inertia, in [1, 1e4] (see the module notes). Default 1: the
        physical rod.
    dt : float or None, optional [s]
        Rod time step. Default: 0.7 of the stability limit :meth:`stable_step` (which grows
        with ``√inertia_scale``). A larger step than the limit is refused.
    settings : cilia.video.ExtractionSettings or None, optional
        The curvature fit's settings (margins, method), as for video. Default
        ``ExtractionSettings(joint=False)`` (see the module notes).

    Attributes
    ----------
    time : float [s]
        Simulated time since :meth:`reset`.
    dt : float [s]
        The rod's time step (given or chosen).

    Raises
    ------
    ValueError
        A ``geometry`` that is not a :class:`~cilia.CiliumGeometry`, or ``elements``,
        ``inertia_scale`` or ``dt`` out of range.
    ImportError
        PyElastica (the ``cilia[rod]`` extra) is not installed.
    """

    def __init__(
        self,
        geometry: CiliumGeometry | None = None,
        *,
        elements: tuple[int, int] = (12, 20),
        inertia_scale: float = 1.0,
        dt: float | None = None,
        settings: Any = None,
    ) -> None:
        from cilia.video import ExtractionSettings

        self.geometry = CiliumGeometry() if geometry is None else geometry
        if not isinstance(self.geometry, CiliumGeometry):
            raise ValueError("geometry must be a cilia.CiliumGeometry")
        try:
            n1, n2 = (int(e) for e in elements)
            whole = all(int(e) == e and not isinstance(e, bool) for e in elements)
        except (TypeError, ValueError):
            raise ValueError(f"elements must be two integers >= 4, got {elements!r}") from None
        if not whole or n1 < 4 or n2 < 4 or n1 + n2 > 400:
            raise ValueError(
                f"elements must be two integers >= 4 (at most 400 in all), got {elements!r}"
            )
        if not (
            isinstance(inertia_scale, (int, float))
            and math.isfinite(inertia_scale)
            and 1.0 <= inertia_scale <= 1e4
        ):
            raise ValueError(f"inertia_scale must be in [1, 1e4], got {inertia_scale!r}")
        self.elements = (n1, n2)
        self.inertia_scale = float(inertia_scale)
        self.settings = settings if settings is not None else ExtractionSettings(joint=False)
        # Centreline samples for the fit: one per 25 µm, as a camera resolving the 1-mm
        # diameter with ~40 px would see it.
        self._samples = max(64, round(self.geometry.total_length / 25e-6) + 1)
        limit = self.stable_step()
        if dt is None:
            dt = 0.7 * limit
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and 0 < dt <= limit):
            raise ValueError(
                f"dt must be in (0, {limit:.3e}] s (the rod's stability limit), got {dt!r}"
            )
        self.dt = float(dt)
        self._build()
        self.time = 0.0

    # --- construction ----------------------------------------------------------------------
    def _density(self) -> float:
        g = self.geometry
        return (g.body_density + g.fluid_density) * self.inertia_scale

    def stable_step(self) -> float:
        """The explicit integrator's stability limit.

        Returns
        -------
        float [s]
            The smaller of the bending-wave limit ``dx²/(2√(EI/ρA))`` of the stiffest segment
            and the axial-wave limit ``dx/√(E_w/ρ)`` (shear is slower), for the finest element;
            ``ρ`` includes the fluid's added mass and :attr:`inertia_scale`.
        """
        g = self.geometry
        rho = self._density()
        dx = min(g.length[0] / self.elements[0], g.length[1] / self.elements[1])
        bend = max(
            math.sqrt(e * g.second_moment / (rho * g.section_area)) for e in g.youngs_modulus
        )
        axial = math.sqrt(g.wall_modulus / rho)
        return min(dx * dx / (2.0 * bend), dx / axial)

    def _build(self) -> None:
        ea, _ = _elastica()
        g = self.geometry
        n1, n2 = self.elements
        dx1, dx2 = g.length[0] / n1, g.length[1] / n2
        lengths = np.r_[dx1, np.full(n1, dx1), np.full(n2, dx2)]
        n = lengths.size
        # Node 0 is inside the holder, node 1 is the base (s = 0), node n the tip.
        self._s_nodes = np.r_[0.0, np.cumsum(lengths)] - dx1
        position = np.zeros((3, n + 1))
        position[1] = self._s_nodes
        rho = self._density()

        class Simulator(ea.BaseSystemCollection, ea.Constraints, ea.Forcing):
            pass

        with _quiet_root_logger():
            rod = ea.CosseratRod.straight_rod(
                n,
                position[:, 0],
                np.array([0.0, 1.0, 0.0]),
                np.array([1.0, 0.0, 0.0]),
                float(self._s_nodes[-1] - self._s_nodes[0]),
                g.radius,
                rho,
                youngs_modulus=g.youngs_modulus[0],
                position=position,
            )
        # Per-element moduli: bending from each segment's effective E (the holder element is
        # clamped, so its value only enters the base node's average), stretch and shear from
        # the wall material (Poisson ratio 1/2, Timoshenko factor 27/28 as PyElastica uses).
        e_bend = np.r_[
            g.youngs_modulus[0], np.full(n1, g.youngs_modulus[0]), np.full(n2, g.youngs_modulus[1])
        ]
        area, second = g.section_area, g.second_moment
        shear = g.wall_modulus / 3.0
        for k in range(n):
            rod.shear_matrix[:, :, k] = np.diag(
                [27.0 / 28.0 * shear * area, 27.0 / 28.0 * shear * area, g.wall_modulus * area]
            )
        # Bending (and twist) compliance per element, the holder's zero (it is rigid); each
        # Voronoi domain is half of two elements in series, so its stiffness is the
        # length-weighted *harmonic* mean (PyElastica's default is the arithmetic mean, which
        # is O(dx) off at the stiffness jump between segments and at the clamp).
        compliance = 1.0 / np.stack([e_bend * second, e_bend * second, e_bend / 3.0 * 2.0 * second])
        compliance[:, 0] = 0.0
        rest = rod.rest_lengths
        voronoi = (rest[1:] + rest[:-1]) / (
            compliance[:, 1:] * rest[1:] + compliance[:, :-1] * rest[:-1]
        )
        for k in range(n - 1):
            rod.bend_matrix[:, :, k] = np.diag(voronoi[:, k])
        sim = Simulator()
        sim.append(rod)
        sim.constrain(rod).using(
            ea.FixedConstraint, constrained_position_idx=(0, 1), constrained_director_idx=(0,)
        )
        c_normal, c_tangent = g.drag_coefficients()
        # Buoyant weight per node: half of each adjacent element's volume (real densities:
        # inertia_scale changes inertia, not weight).
        volume = area * lengths
        weight = np.zeros(n + 1)
        weight[:-1] += 0.5 * volume
        weight[1:] += 0.5 * volume
        weight *= g.body_density - g.fluid_density
        kernel = _fluid_forces()
        gravity = g.gravity

        # Torques on each element's rotation: about the rod's axis the Stokes drag of a spinning
        # cylinder, 4πμr² per unit length; about the two transverse axes only a weak damper
        # of the shear mode (directors rocking against the centreline at ~60 kHz, invisible to
        # a camera and untouched by translational drag), at a fixed decay rate. Its share of
        # the bending dissipation is ~1e-3 of the fluid's (slender-body theory has no local
        # rotational drag about transverse axes at this order).
        inertia = rho * second * lengths
        spin = np.zeros((3, n))
        spin[:2] = _SHEAR_MODE_DECAY * inertia
        spin[2] = 4.0 * math.pi * g.viscosity * g.radius**2 * lengths

        class Fluid(ea.NoForces):
            def apply_torques(self, system: Any, time: Any = 0.0) -> None:
                system.external_torques -= spin * system.omega_collection

            def apply_forces(self, system: Any, time: Any = 0.0) -> None:
                kernel(
                    system.position_collection,
                    system.velocity_collection,
                    system.external_forces,
                    c_normal,
                    c_tangent,
                    weight,
                    gravity[0],
                    gravity[1],
                )

        sim.add_forcing_to(rod).using(Fluid)
        with _quiet_root_logger():
            sim.finalize()
        self._sim, self._rod = sim, rod
        self._stepper = ea.PositionVerlet()
        # The Voronoi domains' rest curvature per unit actuation curvature of each segment.
        v = rest.size - 1
        w1 = np.zeros(v)
        w2 = np.zeros(v)
        w1[0] = 0.5  # the base node's domain is half inside the (equally long) holder element
        w1[1:n1] = 1.0
        w1[n1] = dx1 / (dx1 + dx2)
        w2[n1] = dx2 / (dx1 + dx2)
        w2[n1 + 1 :] = 1.0
        self._weights = (w1, w2)
        self._initial = {
            name: np.array(getattr(rod, name), copy=True)
            for name in (
                "position_collection",
                "velocity_collection",
                "omega_collection",
                "acceleration_collection",
                "alpha_collection",
                "director_collection",
                "rest_kappa",
            )
        }

    # --- protocol --------------------------------------------------------------------------
    def reset(self) -> Measurement:
        """Straight and at rest, valves off, time 0.

        Returns
        -------
        Measurement
            The camera's view of the rod at rest (see :meth:`measure`).
        """
        for name, value in self._initial.items():
            getattr(self._rod, name)[...] = value
        self.time = 0.0
        return self.measure()

    def _actuate(self, pressure: Array) -> None:
        k = self.geometry.static_curvature((float(pressure[0]), float(pressure[1])))
        w1, w2 = self._weights
        self._rod.rest_kappa[1, :] = w1 * k[0] + w2 * k[1]

    def step(self, pressure: ArrayLike, dt: float) -> Measurement:
        """Holds ``pressure`` for ``dt`` seconds and returns the camera's measurement.

        Parameters
        ----------
        pressure : array_like, shape (2,) [Pa]
            Gauge pressures ``(P1, P2)``, held during the step: each sets its segment's rest
            curvature to the closed-form static curvature.
        dt : float [s]
            Duration of the step, at most ``1e4`` rod steps; it is split into equal rod steps
            no longer than :attr:`dt`.

        Returns
        -------
        Measurement
            The camera's view at the end of the step (see :meth:`measure`).

        Raises
        ------
        ValueError
            A pressure of the wrong shape or not finite, ``dt`` not finite and > 0, or ``dt``
            longer than ``1e4`` rod steps.
        RodDiverged
            The rod's state became non-finite or stretched beyond 50% (with the time).
        """
        p = np.asarray(pressure, dtype=np.float64).ravel()
        if p.shape != (2,) or not np.all(np.isfinite(p)):
            raise ValueError(f"pressure must be two finite numbers (Pa), got {pressure!r}")
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be finite and > 0 (s), got {dt!r}")
        if dt > 1e4 * self.dt:
            raise ValueError(
                f"dt = {dt} s needs more than 1e4 rod steps of {self.dt:.2e} s in one call: "
                "step in shorter intervals"
            )
        self._actuate(p)
        steps = max(1, math.ceil(dt / self.dt - 1e-9))
        h = dt / steps
        t = np.float64(self.time)
        do_step = self._stepper.step
        for _ in range(steps):
            t = do_step(self._sim, t, h)
        self.time += dt
        position = self._rod.position_collection
        if not np.all(np.isfinite(position)) or np.abs(self._rod.sigma).max() > 0.5:
            raise RodDiverged(
                f"the rod diverged within t = {self.time:.6f} s (step {self.dt:.2e} s): "
                "use a smaller dt or more elements"
            )
        return self.measure()

    def measure(self) -> Measurement:
        """The camera's view now.

        Returns
        -------
        Measurement
            The curvatures fitted to the centreline (1/m; see the module notes), the rod's real
            tip (m) and :attr:`time` (s).
        """
        from cilia.video import fit_segments

        nodes = self._rod.position_collection[:2, 1:].T
        # Arclength along the current centreline, rescaled to the calibrated length as
        # `extract` does (the outline's length is what the calibration fixes).
        steps = np.hypot(*np.diff(nodes, axis=0).T)
        s_nodes = np.r_[0.0, np.cumsum(steps)]
        s_nodes *= self.geometry.total_length / s_nodes[-1]
        # A camera sees a continuous centreline, not the rod's nodes: sample a cubic spline
        # through them densely (exact to O(dx^4) on arcs), one spline per segment so that the
        # curvature jump at the junction node stays a jump.
        n1 = self.elements[0]
        s = np.linspace(0.0, s_nodes[-1], self._samples)
        first = s <= s_nodes[n1]
        xy = np.empty((s.size, 2))
        xy[first] = CubicSpline(s_nodes[: n1 + 1], nodes[: n1 + 1], axis=0)(s[first])
        xy[~first] = CubicSpline(s_nodes[n1:], nodes[n1:], axis=0)(s[~first])
        q, _, _ = fit_segments(
            xy,
            s,
            self.geometry.length,
            self.settings,
            tip_margin=self.settings.tip_margin
            if self.settings.tip_margin is not None
            else self.geometry.radius,
        )
        return Measurement(q=q, tip=nodes[-1].copy(), time=self.time)

    @property
    def centreline(self) -> Array:
        """The rod's centreline nodes from the base to the tip.

        A copy, shape ``(N, 2)`` with ``N = n1 + n2 + 1`` nodes, in m (base frame).
        """
        return self._rod.position_collection[:2, 1:].T.copy()

    @property
    def strain(self) -> float:
        """Largest stretch or shear strain along the rod.

        A float, dimensionless: :meth:`step` raises :class:`RodDiverged` beyond 0.5.
        """
        return float(np.abs(self._rod.sigma).max())

    def __repr__(self) -> str:
        return (
            f"RodCilium(elements={self.elements}, dt={self.dt:.3e}, "
            f"inertia_scale={self.inertia_scale})"
        )
