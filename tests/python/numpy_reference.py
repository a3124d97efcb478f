"""Independent pure-NumPy reference model of the two-segment PCC cilium.

The pytest suite checks the Rust bindings against this module, and a benchmark compares its
speed with the Rust closed loop. Agreement only means something if the two are computed
differently, so nothing here uses the closed-form PCC formulas of DESIGN.md §3 (the sinc-type
kernels and their Taylor branches):

- positions are numerical integrals of the tangent angle, ``p(s) = ∫ [sin φ, cos φ] du``, by
  Gauss–Legendre quadrature (exact to rounding for the bending angles of interest, and through
  ``q = 0`` without any branch);
- first derivatives with respect to ``q`` are complex-step derivatives of those integrals
  (exact to rounding, no cancellation);
- second derivatives (``J̇``, ``∂M/∂q`` and so ``C``) are central differences of the exact first
  derivatives with one Richardson extrapolation;
- ``M`` is read off the kinetic energy by polarization, the centres of mass are nested
  quadratures of ``p(s)``, and ``q̄''`` is the finite-difference rate of ``q̄'`` along the
  CLIK flow.

Conventions and units are those of DESIGN.md §2: base at the origin, base tangent along +y,
``q_i`` curvature in 1/m (``q > 0`` bends toward +x), SI throughout. Generalized forces are in
N·m², ``M`` in kg·m⁴, ``K`` in N·m³, ``D`` in N·s·m³, ``A`` in m⁴, pressures in Pa.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.polynomial.legendre import leggauss

__all__ = [
    "CS_ANGLE",
    "FD_ANGLE",
    "N_DRAG",
    "N_NODES",
    "ClosedLoopResult",
    "DesignLoop",
    "RefParams",
    "angular_jacobians",
    "centres_of_mass",
    "centres_of_mass_jacobian",
    "christoffel",
    "clik_rates",
    "closed_loop",
    "computed_torque",
    "coriolis",
    "damped_pinv",
    "damping_matrix",
    "design_loop",
    "diagonal_damping",
    "dynamics_terms",
    "elastic_force",
    "forward_dynamics",
    "full_drag_matrix",
    "gravity_force",
    "gravity_potential",
    "inverse_dynamics",
    "kinetic_energy",
    "mass_matrix",
    "mass_matrix_gradient",
    "nominal",
    "point",
    "point_jacobian",
    "point_jacobian_derivative",
    "potential_energy",
    "rk4_step",
    "simulate",
    "tangent_angle",
    "tip",
    "tip_jacobian",
    "tip_jacobian_derivative",
    "total_energy",
    "unit_drag_matrix",
]

#: Gauss–Legendre nodes per segment (and per nesting level) for positions and centres of mass.
#: The integrands are entire in ``u``; the error of an n-point rule on a segment bent by θ is
#: about ``(θ/2)^(2n) / (2n)!``, below 1e-16 relative for ``|θ| ≲ 2π`` with n = 16.
N_NODES = 16
#: Gauss–Legendre nodes per segment for the drag integral ``∫ J_sᵀ J_s ds`` (DESIGN.md §5).
N_DRAG = 40
#: Imaginary step of the complex-step derivative, as a bending angle (rad). Any value far below
#: sqrt(machine epsilon) gives the derivative exactly; this one cannot underflow either.
CS_ANGLE = 1e-20
#: Real step of the central differences, as a bending angle (rad). With one Richardson level the
#: truncation error is ~ε⁴/480 and the rounding error ~3e-16/ε (relative): 2e-3 balances them
#: at a few 1e-13.
FD_ANGLE = 2e-3

# Central differences at ±ε and ±ε/2: (4 D(ε/2) − D(ε))/3 cancels the ε² term.
_FD_STEPS = np.array([1.0, -1.0, 0.5, -0.5])
# Directions whose kinetic energies give M by polarization: e1, e2, e1 + e2, e1 − e2.
_POLAR = np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0], [1.0, -1.0]])


# --------------------------------------------------------------------------------------------
# Parameters
# --------------------------------------------------------------------------------------------


@dataclass(eq=False)
class RefParams:
    """Parameters of the two-segment cilium (eq. (1) of the paper, DESIGN.md §4–§5).

    Segment 1 is at the base. Per-segment fields are arrays of shape ``(2,)``.

    Parameters
    ----------
    length : ndarray, shape (2,)
        Segment lengths ``L_i`` (m).
    mass : ndarray, shape (2,)
        Body masses ``m_i`` (kg), lumped at each arc's centre of mass.
    added_mass : ndarray, shape (2,)
        Fluid added masses (kg): inertia only, no weight.
    inertia : ndarray, shape (2,)
        Rotational inertias ``I_i`` about each centre of mass (kg·m²).
    stiffness : ndarray, shape (2,)
        ``k_i`` (N·m³), ``K = diag(k)``.
    area : ndarray, shape (2,)
        Area factors ``a_i`` (m⁴), ``A = diag(a)``.
    damping : ndarray, shape (2, 3)
        Rows ``[d0, d2, d4]`` of the diagonal damping ``d_i(q) = d0 + d2 q² + d4 q⁴`` (eq. (2)).
    damping_model : {'diagonal', 'full_drag'}
        Which damping matrix the dynamics use.
    drag_coefficient : float
        Drag ``d`` per unit length (N·s/m²) of ``D_full = d ∫ J_sᵀ J_s ds``.
    pressure_min, pressure_max : ndarray, shape (2,)
        Valve pressure limits (Pa, gauge).
    gravity : ndarray, shape (2,)
        Gravitational acceleration in the base frame (m/s²); zero disables gravity.
    body_density, fluid_density : float
        Densities (kg/m³) for the buoyancy factor ``1 − ρ_fluid/ρ_body``.
    """

    length: np.ndarray
    mass: np.ndarray
    added_mass: np.ndarray
    inertia: np.ndarray
    stiffness: np.ndarray
    area: np.ndarray
    damping: np.ndarray
    damping_model: str
    drag_coefficient: float
    pressure_min: np.ndarray
    pressure_max: np.ndarray
    gravity: np.ndarray
    body_density: float
    fluid_density: float

    def __post_init__(self) -> None:
        for name in (
            "length",
            "mass",
            "added_mass",
            "inertia",
            "stiffness",
            "area",
            "pressure_min",
            "pressure_max",
            "gravity",
        ):
            value = np.array(getattr(self, name), dtype=float)
            if value.shape != (2,):
                raise ValueError(f"{name} must have shape (2,), got {value.shape}")
            setattr(self, name, value)
        self.damping = np.array(self.damping, dtype=float)
        if self.damping.shape != (2, 3):
            raise ValueError(f"damping must have shape (2, 3), got {self.damping.shape}")
        if self.damping_model not in ("diagonal", "full_drag"):
            raise ValueError(
                f"damping_model must be 'diagonal' or 'full_drag', not {self.damping_model!r}"
            )
        self.drag_coefficient = float(self.drag_coefficient)
        self.body_density = float(self.body_density)
        self.fluid_density = float(self.fluid_density)
        if not np.all(self.length > 0):
            raise ValueError("length must be > 0")

    @classmethod
    def nominal(cls) -> RefParams:
        """The nominal default cilium (the same numbers as the Rust ``CiliumParams::nominal``).

        Returns
        -------
        RefParams
            3 mm base and 5 mm tip segment of 1 mm PDMS in glycerol, diagonal damping, no
            gravity (an assumption, DESIGN.md §9).
        """
        return cls(
            length=[3e-3, 5e-3],
            mass=[2.4268803248981156e-6, 4.044800541496859e-6],
            added_mass=[2.971161252132547e-6, 4.951935420220911e-6],
            inertia=[4.2002112030791296e-12, 1.8995999954088907e-11],
            stiffness=[5.5974549952056254e-11, 2.1179376268334644e-11],
            area=[2.9850950371776596e-13, 5.808783347732979e-14],
            damping=[
                [4.477147254683636e-12, -1.643352998716912e-18, 3.8836430125042743e-25],
                [8.471113003037917e-13, -8.34609923858578e-19, 3.5562251405360916e-25],
            ],
            damping_model="diagonal",
            drag_coefficient=5.421920324693668,
            pressure_min=[0.0, 0.0],
            pressure_max=[120e3, 140e3],
            gravity=[0.0, 0.0],
            body_density=1030.0,
            fluid_density=1261.0,
        )

    def replace(self, **changes) -> RefParams:
        """A copy with some fields changed (``dataclasses.replace``).

        Parameters
        ----------
        **changes
            Field values to change.

        Returns
        -------
        RefParams
            The modified copy.
        """
        return dataclasses.replace(self, **changes)

    @property
    def total_length(self) -> float:
        """``L1 + L2`` (m)."""
        return float(self.length[0] + self.length[1])

    @property
    def inertial_mass(self) -> np.ndarray:
        """Mass moving with each centre of mass, body plus added mass (kg), shape (2,)."""
        return self.mass + self.added_mass

    @property
    def buoyant_mass(self) -> np.ndarray:
        """Weight factor ``m_i (1 − ρ_fluid/ρ_body)`` (kg), shape (2,) (DESIGN.md §4)."""
        return self.mass * (1.0 - self.fluid_density / self.body_density)

    @property
    def has_gravity(self) -> bool:
        """True when any gravity component is non-zero."""
        return bool(np.any(self.gravity != 0.0))


def nominal() -> RefParams:
    """The nominal default cilium, see :meth:`RefParams.nominal`.

    Returns
    -------
    RefParams
        The nominal parameters.
    """
    return RefParams.nominal()


# --------------------------------------------------------------------------------------------
# Quadrature rules: every kinematic quantity is Σ_n W[m, n] · [sin φ(u_n), cos φ(u_n)]
# --------------------------------------------------------------------------------------------


class _Rule:
    """A quadrature rule over the backbone: output m is ``Σ_n w[m, n] [sin φ_n, cos φ_n]``.

    The tangent angle at the rule's arclengths ``u_n`` is linear in ``q`` (DESIGN.md §2):
    ``φ_n = q1 u_n`` on segment 1 and ``q1 L1 + q2 (u_n − L1)`` on segment 2, stored as
    ``φ = q @ angle`` with ``angle`` of shape (2, n). Outputs are positions at given arclengths
    or nested averages of positions.
    """

    def __init__(self, l1: float, u1: np.ndarray, u2: np.ndarray, w: np.ndarray) -> None:
        self.l1, self.u1, self.u2, self.w = l1, u1, u2, w
        self.angle = np.stack(
            [
                np.concatenate([u1, np.full(u2.size, l1)]),
                np.concatenate([np.zeros(u1.size), u2 - l1]),
            ]
        )
        self.wt = np.ascontiguousarray(w.T)


def _eval_rule(rule: _Rule, q: np.ndarray) -> np.ndarray:
    """Outputs of ``rule`` for real configurations ``q`` (..., 2) -> (..., m, 2)."""
    phi = q @ rule.angle
    return np.moveaxis(np.stack([np.sin(phi), np.cos(phi)]) @ rule.wt, 0, -1)


def _point_rule(l1: float, l2: float, s: np.ndarray, n: int = N_NODES) -> _Rule:
    """Rule whose row j is the position ``p(s_j) = ∫_0^{s_j} t(u) du`` (GL, n nodes per piece)."""
    s = np.asarray(s, dtype=float).ravel()
    if np.any(s < 0.0) or np.any(s > (l1 + l2) * (1.0 + 1e-15)):
        raise ValueError("arclength s must lie in [0, L1 + L2]")
    x, w = leggauss(n)
    unit, half = 0.5 * (x + 1.0), 0.5 * w
    on1 = s <= l1
    i1 = np.flatnonzero(on1)
    i2 = np.flatnonzero(~on1)
    # Segment-1 points: one full-segment rule shared by every s beyond L1, then one partial
    # rule on [0, s_j] per s_j on segment 1.
    u1 = np.concatenate([l1 * unit, (s[i1, None] * unit).ravel()])
    u2 = (l1 + (s[i2, None] - l1) * unit).ravel()
    n1, n2 = u1.size, u2.size
    wmat = np.zeros((s.size, n1 + n2))
    for k, j in enumerate(i1):
        wmat[j, n + k * n : n + (k + 1) * n] = s[j] * half
    for k, j in enumerate(i2):
        wmat[j, :n] = l1 * half
        wmat[j, n1 + k * n : n1 + (k + 1) * n] = (s[j] - l1) * half
    return _Rule(l1=l1, u1=u1, u2=u2, w=wmat)


@functools.lru_cache(maxsize=64)
def _tip_rule(l1: float, l2: float) -> _Rule:
    return _point_rule(l1, l2, np.array([l1 + l2]))


@functools.lru_cache(maxsize=64)
def _com_rule(l1: float, l2: float) -> _Rule:
    """Nested rule: row i is ``c_i = (1/L_i) ∫_{segment i} p(s) ds`` (DESIGN.md §4).

    The outer integral is an n-point GL rule over the segment; each of its nodes is a position
    computed by the inner rule of :func:`_point_rule`.
    """
    x, w = leggauss(N_NODES)
    unit, half = 0.5 * (x + 1.0), 0.5 * w
    outer = np.concatenate([l1 * unit, l1 + l2 * unit])
    inner = _point_rule(l1, l2, outer)
    # (1/L_i) · (L_i w_j / 2) = w_j / 2 for either segment.
    avg = np.zeros((2, outer.size))
    avg[0, :N_NODES] = half
    avg[1, N_NODES:] = half
    return _Rule(l1=l1, u1=inner.u1, u2=inner.u2, w=avg @ inner.w)


@functools.lru_cache(maxsize=64)
def _drag_rule(l1: float, l2: float) -> tuple[_Rule, np.ndarray]:
    """Positions at N_DRAG GL nodes per segment, with the outer weights of ``∫ ds``."""
    x, w = leggauss(N_DRAG)
    unit, half = 0.5 * (x + 1.0), 0.5 * w
    outer = np.concatenate([l1 * unit, l1 + l2 * unit])
    weights = np.concatenate([l1 * half, l2 * half])
    return _point_rule(l1, l2, outer), weights


def _key(params_or_length) -> tuple[float, float]:
    length = getattr(params_or_length, "length", params_or_length)
    return float(length[0]), float(length[1])


# --------------------------------------------------------------------------------------------
# Derivative machinery
# --------------------------------------------------------------------------------------------


def _cs_directional(rule: _Rule, q: np.ndarray, v: np.ndarray, total: float):
    """Value and complex-step derivative of ``rule`` at ``q`` along ``v`` (both (..., 2)).

    Returns value and derivative, broadcast shape (..., m, 2). The step ``η`` is scaled so that
    the imaginary bending angles are at most ``CS_ANGLE``; zero directions give zero.
    """
    q = np.asarray(q, dtype=float)
    v = np.asarray(v, dtype=float)
    scale = np.max(np.abs(v), axis=-1, keepdims=True)
    eta = CS_ANGLE / (total * np.where(scale > 0.0, scale, 1.0))
    # φ is linear in q, so φ(q + iηv) = φ(q) + iψ with ψ = φ(ηv): the real angles are shared by
    # all directions (computed once per configuration), only the imaginary ones differ.
    phi = q @ rule.angle
    psi = (eta * v) @ rule.angle
    sin, cos = np.sin(phi), np.cos(phi)
    # sin(φ + iψ) = sin φ cosh ψ + i cos φ sinh ψ, cos(φ + iψ) = cos φ cosh ψ − i sin φ sinh ψ:
    # the complex sine written out in real arithmetic (numpy's complex path is several times
    # slower here, mostly in complex matmuls). By the choice of η, |ψ| ≤ CS_ANGLE, where
    # cosh ψ and sinh ψ round to exactly 1 and ψ, so the real part is f(q) itself.
    value = np.stack([sin, cos]) @ rule.wt
    imag = np.stack([cos * psi, -sin * psi]) @ rule.wt
    # Im f(q + iηv)/η = f'(q)v + O(η²) with no subtractive cancellation: exact to rounding.
    deriv = np.moveaxis(imag, 0, -1) / eta[..., None]
    return np.broadcast_to(np.moveaxis(value, 0, -1), deriv.shape), deriv


def _cs_jacobian(rule: _Rule, q: np.ndarray, total: float):
    """Value (..., m, 2) and Jacobian (..., m, 2, 2) of ``rule`` at ``q`` (..., 2)."""
    q = np.asarray(q, dtype=float)
    value, d = _cs_directional(rule, q[..., None, :], np.eye(2), total)
    # d[..., k, m, a] = ∂p_a/∂q_k at output m.
    return value[..., 0, :, :], np.moveaxis(d, -3, -1)


def _fd_points(q: np.ndarray, v: np.ndarray, length: np.ndarray):
    """Evaluation points of the Richardson central difference at ``q`` along ``v`` (..., 2).

    The step is ``FD_ANGLE`` in bending angle (the largest ``|v_i| L_i`` is normalized to one),
    because the model varies on the scale of a radian of bending, not of a unit of curvature.
    Returns the points (4, ..., 2) and the normalization (...,).
    """
    q = np.asarray(q, dtype=float)
    v = np.asarray(v, dtype=float)
    q, v = np.broadcast_arrays(q, v)
    scale = np.max(np.abs(v) * length, axis=-1)
    unit = v / np.where(scale > 0.0, scale, 1.0)[..., None]
    steps = FD_ANGLE * _FD_STEPS.reshape((4,) + (1,) * q.ndim)
    return q[None] + steps * unit[None], scale


def _fd_combine(values: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """Richardson central difference from the values (4, ...) at the points of _fd_points."""
    d1 = (values[0] - values[1]) / (2.0 * FD_ANGLE)
    d2 = (values[2] - values[3]) / FD_ANGLE
    s = np.asarray(scale).reshape(np.shape(scale) + (1,) * (d1.ndim - np.ndim(scale)))
    return (4.0 * d2 - d1) / 3.0 * s


def _fd_along(f: Callable, q: np.ndarray, v: np.ndarray, length: np.ndarray) -> np.ndarray:
    """``d/dε f(q + ε v)`` at 0 for a batched function ``f`` (Richardson central difference)."""
    pts, scale = _fd_points(q, v, length)
    return _fd_combine(f(pts), scale)


# --------------------------------------------------------------------------------------------
# Kinematics (DESIGN.md §2–§3)
# --------------------------------------------------------------------------------------------


def tangent_angle(params: RefParams, q: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Tangent angle ``φ(s)`` from +y toward +x (DESIGN.md §2).

    Parameters
    ----------
    params : RefParams
        Only ``length`` is used.
    q : ndarray, shape (2,)
        Curvatures (1/m).
    s : float or ndarray, shape (m,)
        Arclengths in ``[0, L1 + L2]`` (m).

    Returns
    -------
    float or ndarray, shape (m,)
        ``q1 s`` on segment 1, ``q1 L1 + q2 (s − L1)`` on segment 2 (rad).
    """
    l1 = params.length[0]
    s = np.asarray(s, dtype=float)
    return np.where(s <= l1, q[0] * s, q[0] * l1 + q[1] * (s - l1))


def point(params: RefParams, q: np.ndarray, s) -> np.ndarray:
    """Position of the backbone at arclength ``s``, by quadrature of the tangent.

    Parameters
    ----------
    params : RefParams
        Only ``length`` is used.
    q : ndarray, shape (..., 2)
        Curvatures (1/m).
    s : float or ndarray, shape (m,)
        Arclengths in ``[0, L1 + L2]`` (m).

    Returns
    -------
    ndarray, shape (..., 2) for scalar ``s``, else (..., m, 2)
        ``p(s) = ∫_0^s [sin φ, cos φ] du`` (m).
    """
    rule = _point_rule(*_key(params), s)
    p = _eval_rule(rule, np.asarray(q, dtype=float))
    return p[..., 0, :] if np.ndim(s) == 0 else p


def tip(params: RefParams, q: np.ndarray) -> np.ndarray:
    """Tip position ``h(q) = p(L1 + L2)``.

    Parameters
    ----------
    params : RefParams
        Only ``length`` is used.
    q : ndarray, shape (..., 2)
        Curvatures (1/m).

    Returns
    -------
    ndarray, shape (..., 2)
        Tip position (m).
    """
    return _eval_rule(_tip_rule(*_key(params)), np.asarray(q, dtype=float))[..., 0, :]


def point_jacobian(params: RefParams, q: np.ndarray, s) -> np.ndarray:
    """``J_s = ∂p(s)/∂q`` by complex step.

    Parameters
    ----------
    params : RefParams
        Only ``length`` is used.
    q : ndarray, shape (..., 2)
        Curvatures (1/m).
    s : float or ndarray, shape (m,)
        Arclengths (m).

    Returns
    -------
    ndarray, shape (..., 2, 2) for scalar ``s``, else (..., m, 2, 2)
        ``J[..., a, k] = ∂p_a/∂q_k`` (m²).
    """
    _, jac = _cs_jacobian(_point_rule(*_key(params), s), q, params.total_length)
    return jac[..., 0, :, :] if np.ndim(s) == 0 else jac


def tip_jacobian(params: RefParams, q: np.ndarray) -> np.ndarray:
    """``J_tip = ∂h/∂q`` by complex step.

    Parameters
    ----------
    params : RefParams
        Only ``length`` is used.
    q : ndarray, shape (..., 2)
        Curvatures (1/m).

    Returns
    -------
    ndarray, shape (..., 2, 2)
        ``J[..., a, k] = ∂h_a/∂q_k`` (m²).
    """
    _, jac = _cs_jacobian(_tip_rule(*_key(params)), q, params.total_length)
    return jac[..., 0, :, :]


def point_jacobian_derivative(params: RefParams, q: np.ndarray, qd: np.ndarray, s) -> np.ndarray:
    """``J̇_s = Σ_k ∂J_s/∂q_k q̇_k`` by Richardson central differences of the exact ``J_s``.

    Parameters
    ----------
    params : RefParams
        Only ``length`` is used.
    q, qd : ndarray, shape (..., 2)
        Curvatures (1/m) and their rates (1/(m·s)).
    s : float or ndarray, shape (m,)
        Arclengths (m).

    Returns
    -------
    ndarray, shape (..., 2, 2) for scalar ``s``, else (..., m, 2, 2)
        ``J̇_s`` (m²/s).
    """
    return _fd_along(lambda x: point_jacobian(params, x, s), q, qd, params.length)


def tip_jacobian_derivative(params: RefParams, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """``J̇_tip = Σ_k ∂J_tip/∂q_k q̇_k`` by Richardson central differences of the exact ``J``.

    Parameters
    ----------
    params : RefParams
        Only ``length`` is used.
    q, qd : ndarray, shape (..., 2)
        Curvatures (1/m) and their rates (1/(m·s)).

    Returns
    -------
    ndarray, shape (..., 2, 2)
        ``J̇_tip`` (m²/s); about 1e-12 relative.
    """
    return _fd_along(lambda x: tip_jacobian(params, x), q, qd, params.length)


def centres_of_mass(params: RefParams, q: np.ndarray) -> np.ndarray:
    """Centres of mass of the two arcs, ``c_i = (1/L_i) ∫_{segment i} p(s) ds`` (nested GL).

    Parameters
    ----------
    params : RefParams
        Only ``length`` is used.
    q : ndarray, shape (..., 2)
        Curvatures (1/m).

    Returns
    -------
    ndarray, shape (..., 2, 2)
        ``c[..., i, :]`` is the centre of segment ``i`` (m).
    """
    return _eval_rule(_com_rule(*_key(params)), np.asarray(q, dtype=float))


def centres_of_mass_jacobian(params: RefParams, q: np.ndarray) -> np.ndarray:
    """``J_ci = ∂c_i/∂q`` by complex step.

    Parameters
    ----------
    params : RefParams
        Only ``length`` is used.
    q : ndarray, shape (..., 2)
        Curvatures (1/m).

    Returns
    -------
    ndarray, shape (..., 2, 2, 2)
        ``J[..., i, a, k] = ∂c_{i,a}/∂q_k`` (m²).
    """
    _, jac = _cs_jacobian(_com_rule(*_key(params)), q, params.total_length)
    return jac


def angular_jacobians(params: RefParams) -> np.ndarray:
    """``J_ωi``: rates of the tangent angle at each arc's midpoint (DESIGN.md §4).

    Parameters
    ----------
    params : RefParams
        Only ``length`` is used.

    Returns
    -------
    ndarray, shape (2, 2)
        Rows ``[L1/2, 0]`` and ``[L1, L2/2]`` (m), so ``ω = J_ω q̇``.
    """
    l1, l2 = params.length
    return np.array([[0.5 * l1, 0.0], [l1, 0.5 * l2]])


# --------------------------------------------------------------------------------------------
# Dynamics (DESIGN.md §4, eq. (1))
# --------------------------------------------------------------------------------------------


def _kinetic_from_rates(params: RefParams, cdot: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """Lumped-mass kinetic energy from centre velocities (..., 2, 2) and rates (..., 2)."""
    omega = qd @ angular_jacobians(params).T
    translation = 0.5 * np.sum(params.inertial_mass * np.sum(cdot**2, axis=-1), axis=-1)
    rotation = 0.5 * np.sum(params.inertia * omega**2, axis=-1)
    return translation + rotation


def kinetic_energy(params: RefParams, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """Kinetic energy ``T = Σ_i ½ (m_i + m_a,i) |ċ_i|² + ½ I_i ω_i²`` (DESIGN.md §4).

    ``ċ_i`` is the complex-step derivative of the nested-quadrature centre along ``q̇``; ``M``
    is not used.

    Parameters
    ----------
    params : RefParams
        Model parameters.
    q, qd : ndarray, shape (..., 2)
        Curvatures (1/m) and rates (1/(m·s)).

    Returns
    -------
    float or ndarray, shape (...)
        ``T`` (J).
    """
    qd = np.asarray(qd, dtype=float)
    _, cdot = _cs_directional(_com_rule(*_key(params)), q, qd, params.total_length)
    return _kinetic_from_rates(params, cdot, qd)


def _mass_matrix_batch(params: RefParams, q: np.ndarray) -> np.ndarray:
    """``M`` at configurations (..., 2) by polarization of ``T`` -> (..., 2, 2)."""
    q = np.asarray(q, dtype=float)
    _, cdot = _cs_directional(
        _com_rule(*_key(params)), q[..., None, :], _POLAR, params.total_length
    )
    t = _kinetic_from_rates(params, cdot, _POLAR)
    # T = ½ q̇ᵀ M q̇ is exactly quadratic: M_jj = 2 T(e_j) and
    # M_12 = [T(e1 + e2) − T(e1 − e2)] / 2, with no truncation error.
    m11 = 2.0 * t[..., 0]
    m22 = 2.0 * t[..., 1]
    m12 = 0.5 * (t[..., 2] - t[..., 3])
    return np.stack([np.stack([m11, m12], -1), np.stack([m12, m22], -1)], -2)


def mass_matrix(params: RefParams, q: np.ndarray) -> np.ndarray:
    """Inertia matrix ``M(q)``, from the kinetic energy by polarization (DESIGN.md §4).

    Parameters
    ----------
    params : RefParams
        Model parameters.
    q : ndarray, shape (..., 2)
        Curvatures (1/m).

    Returns
    -------
    ndarray, shape (..., 2, 2)
        ``M`` (kg·m⁴); exact to rounding.
    """
    return _mass_matrix_batch(params, q)


def _mass_and_gradient(params: RefParams, q: np.ndarray):
    """``M(q)`` and ``∂M/∂q_k`` (k, i, j) from one batched evaluation."""
    pts, scale = _fd_points(np.broadcast_to(q, (2, 2)), np.eye(2), params.length)
    mats = _mass_matrix_batch(
        params, np.concatenate([np.asarray(q, float)[None], pts.reshape(8, 2)])
    )
    return mats[0], _fd_combine(mats[1:].reshape(4, 2, 2, 2), scale)


def mass_matrix_gradient(params: RefParams, q: np.ndarray) -> np.ndarray:
    """``∂M/∂q_k`` by Richardson central differences of the exact ``M``.

    Parameters
    ----------
    params : RefParams
        Model parameters.
    q : ndarray, shape (2,)
        Curvatures (1/m).

    Returns
    -------
    ndarray, shape (2, 2, 2)
        ``dM[k, i, j] = ∂M_ij/∂q_k`` (kg·m⁵); about 1e-12 relative.
    """
    return _mass_and_gradient(params, q)[1]


def _christoffel_from(dm: np.ndarray) -> np.ndarray:
    # Γ[i, j, k] = ½ (∂_k M_ij + ∂_j M_ik − ∂_i M_jk), with dm[k, i, j] = ∂_k M_ij.
    d_k_ij = np.transpose(dm, (1, 2, 0))
    d_j_ik = np.transpose(dm, (1, 0, 2))
    d_i_jk = dm
    return 0.5 * (d_k_ij + d_j_ik - d_i_jk)


def christoffel(params: RefParams, q: np.ndarray) -> np.ndarray:
    """Christoffel symbols of the first kind of ``M``.

    Parameters
    ----------
    params : RefParams
        Model parameters.
    q : ndarray, shape (2,)
        Curvatures (1/m).

    Returns
    -------
    ndarray, shape (2, 2, 2)
        ``Γ[i, j, k] = ½ (∂M_ij/∂q_k + ∂M_ik/∂q_j − ∂M_jk/∂q_i)``, so ``C = Γ · q̇`` (last index).
    """
    return _christoffel_from(mass_matrix_gradient(params, q))


def coriolis(params: RefParams, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """Coriolis/centrifugal matrix ``C(q, q̇) = Σ_k Γ[:, :, k] q̇_k`` (DESIGN.md §4).

    This choice makes ``Ṁ − 2C`` skew-symmetric.

    Parameters
    ----------
    params : RefParams
        Model parameters.
    q, qd : ndarray, shape (2,)
        Curvatures (1/m) and rates (1/(m·s)).

    Returns
    -------
    ndarray, shape (2, 2)
        ``C`` (kg·m⁴/s).
    """
    return christoffel(params, q) @ np.asarray(qd, dtype=float)


def elastic_force(params: RefParams, q: np.ndarray) -> np.ndarray:
    """``K q`` (N·m²).

    Parameters
    ----------
    params : RefParams
        Model parameters.
    q : ndarray, shape (..., 2)
        Curvatures (1/m).

    Returns
    -------
    ndarray, shape (..., 2)
        Elastic generalized force.
    """
    return params.stiffness * np.asarray(q, dtype=float)


def gravity_potential(params: RefParams, q: np.ndarray) -> np.ndarray:
    """``V_g = −Σ_i m_i (1 − ρ_f/ρ_b) g · c_i``: body mass only, added mass has no weight.

    Parameters
    ----------
    params : RefParams
        Model parameters.
    q : ndarray, shape (..., 2)
        Curvatures (1/m).

    Returns
    -------
    float or ndarray, shape (...)
        Buoyancy-corrected gravitational potential (J); 0 without gravity.
    """
    c = centres_of_mass(params, q)
    return -np.sum(params.buoyant_mass * (c @ params.gravity), axis=-1)


def gravity_force(params: RefParams, q: np.ndarray) -> np.ndarray:
    """``G = ∂V_g/∂q`` by complex step of the potential (exact to rounding).

    Parameters
    ----------
    params : RefParams
        Model parameters.
    q : ndarray, shape (2,)
        Curvatures (1/m).

    Returns
    -------
    ndarray, shape (2,)
        ``G`` (N·m²); exactly zero without gravity.
    """
    if not params.has_gravity:
        return np.zeros(2)
    _, dc = _cs_directional(
        _com_rule(*_key(params)), np.asarray(q, float)[None], np.eye(2), params.total_length
    )
    # dc[k, i, a] = ∂c_{i,a}/∂q_k, and V_g is linear in the c_i.
    return -np.einsum("i,kia,a->k", params.buoyant_mass, dc, params.gravity)


def diagonal_damping(params: RefParams, q: np.ndarray) -> np.ndarray:
    """The paper's diagonal damping ``d_i(q_i) = d0 + d2 q_i² + d4 q_i⁴`` (eq. (2)).

    Parameters
    ----------
    params : RefParams
        Model parameters.
    q : ndarray, shape (..., 2)
        Curvatures (1/m).

    Returns
    -------
    ndarray, shape (..., 2)
        ``d_i(q_i)`` (N·s·m³).
    """
    q = np.asarray(q, dtype=float)
    d = params.damping
    return d[:, 0] + q**2 * (d[:, 1] + q**2 * d[:, 2])


def unit_drag_matrix(params: RefParams, q: np.ndarray) -> np.ndarray:
    """``∫_0^{L1+L2} J_sᵀ J_s ds`` with ``J_s`` by complex step (DESIGN.md §5).

    Parameters
    ----------
    params : RefParams
        Only ``length`` is used.
    q : ndarray, shape (2,)
        Curvatures (1/m).

    Returns
    -------
    ndarray, shape (2, 2)
        The drag matrix per unit drag coefficient (m⁵); ``N_DRAG`` GL nodes per segment.
    """
    rule, weights = _drag_rule(*_key(params))
    _, jac = _cs_jacobian(rule, q, params.total_length)
    return np.einsum("m,mak,mal->kl", weights, jac, jac)


def full_drag_matrix(params: RefParams, q: np.ndarray) -> np.ndarray:
    """Resistive-force drag ``D_full = d ∫ J_sᵀ J_s ds`` (DESIGN.md §5).

    Parameters
    ----------
    params : RefParams
        Model parameters (``drag_coefficient`` is ``d``).
    q : ndarray, shape (2,)
        Curvatures (1/m).

    Returns
    -------
    ndarray, shape (2, 2)
        ``D_full`` (N·s·m³).
    """
    return params.drag_coefficient * unit_drag_matrix(params, q)


def damping_matrix(params: RefParams, q: np.ndarray) -> np.ndarray:
    """The damping matrix of the configured model: ``diag(d_i(q_i))`` or ``D_full``.

    Parameters
    ----------
    params : RefParams
        Model parameters.
    q : ndarray, shape (2,)
        Curvatures (1/m).

    Returns
    -------
    ndarray, shape (2, 2)
        ``D(q)`` (N·s·m³).
    """
    if params.damping_model == "full_drag":
        return full_drag_matrix(params, q)
    return np.diag(diagonal_damping(params, q))


def dynamics_terms(params: RefParams, q: np.ndarray, qd: np.ndarray):
    """``M``, ``C``, ``D`` and ``G`` at one state, sharing one batched evaluation of ``M``.

    Parameters
    ----------
    params : RefParams
        Model parameters.
    q, qd : ndarray, shape (2,)
        Curvatures (1/m) and rates (1/(m·s)).

    Returns
    -------
    m, c, d : ndarray, shape (2, 2)
        Inertia, Coriolis and damping matrices.
    g : ndarray, shape (2,)
        Gravity force.
    """
    m, dm = _mass_and_gradient(params, q)
    c = _christoffel_from(dm) @ np.asarray(qd, dtype=float)
    return m, c, damping_matrix(params, q), gravity_force(params, q)


def forward_dynamics(
    params: RefParams, q: np.ndarray, qd: np.ndarray, pressure: np.ndarray
) -> np.ndarray:
    """``q̈ = M⁻¹ (A P − C q̇ − K q − D q̇ − G)`` (eq. (1)).

    Parameters
    ----------
    params : RefParams
        Model parameters.
    q, qd : ndarray, shape (2,)
        Curvatures (1/m) and rates (1/(m·s)).
    pressure : ndarray, shape (2,)
        Pressures (Pa).

    Returns
    -------
    ndarray, shape (2,)
        ``q̈`` (1/(m·s²)).
    """
    q = np.asarray(q, dtype=float)
    qd = np.asarray(qd, dtype=float)
    m, c, d, g = dynamics_terms(params, q, qd)
    force = (
        params.area * np.asarray(pressure, dtype=float) - c @ qd - params.stiffness * q - d @ qd - g
    )
    return np.linalg.solve(m, force)


def inverse_dynamics(
    params: RefParams, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray
) -> np.ndarray:
    """Generalized force ``A P = M q̈ + C q̇ + K q + D q̇ + G`` (N·m²).

    Parameters
    ----------
    params : RefParams
        Model parameters.
    q, qd, qdd : ndarray, shape (2,)
        Curvatures, rates and accelerations.

    Returns
    -------
    ndarray, shape (2,)
        The actuation force; divide by ``area`` for the pressures.
    """
    q = np.asarray(q, dtype=float)
    qd = np.asarray(qd, dtype=float)
    m, c, d, g = dynamics_terms(params, q, qd)
    return m @ np.asarray(qdd, dtype=float) + c @ qd + params.stiffness * q + d @ qd + g


def potential_energy(params: RefParams, q: np.ndarray) -> np.ndarray:
    """Elastic plus buoyancy-corrected gravitational potential ``½ qᵀ K q + V_g`` (J).

    Parameters
    ----------
    params : RefParams
        Model parameters.
    q : ndarray, shape (..., 2)
        Curvatures (1/m).

    Returns
    -------
    float or ndarray, shape (...)
        ``V`` (J).
    """
    q = np.asarray(q, dtype=float)
    elastic = 0.5 * np.sum(params.stiffness * q**2, axis=-1)
    if not params.has_gravity:
        return elastic
    return elastic + gravity_potential(params, q)


def total_energy(params: RefParams, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """``T + V`` (J).

    Parameters
    ----------
    params : RefParams
        Model parameters.
    q, qd : ndarray, shape (..., 2)
        Curvatures and rates.

    Returns
    -------
    float or ndarray, shape (...)
        Mechanical energy (J).
    """
    return kinetic_energy(params, q, qd) + potential_energy(params, q)


# --------------------------------------------------------------------------------------------
# Integration
# --------------------------------------------------------------------------------------------


def rk4_step(f: Callable, t: float, x: np.ndarray, dt: float) -> np.ndarray:
    """One classical fourth-order Runge–Kutta step of ``x' = f(t, x)``.

    Parameters
    ----------
    f : callable
        ``f(t, x) -> x'``.
    t : float
        Time at the start of the step (s).
    x : ndarray
        State at ``t``.
    dt : float
        Step (s).

    Returns
    -------
    ndarray
        State at ``t + dt``.
    """
    k1 = f(t, x)
    k2 = f(t + 0.5 * dt, x + 0.5 * dt * k1)
    k3 = f(t + 0.5 * dt, x + 0.5 * dt * k2)
    k4 = f(t + dt, x + dt * k3)
    return x + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def _check_state(
    params: RefParams, x: np.ndarray, t: float, max_bend: float = 8.0 * math.pi
) -> None:
    # DESIGN.md §4: report divergence instead of returning NaN.
    if not np.all(np.isfinite(x)) or np.any(np.abs(x[:2] * params.length) > max_bend):
        raise FloatingPointError(f"simulation diverged at t = {t:.6f} s (state {x})")


def simulate(
    params: RefParams,
    x0: np.ndarray,
    pressure: Callable | None,
    dt: float,
    duration: float,
    record_every: int = 1,
):
    """Open-loop RK4 simulation of eq. (1) at a fixed step.

    Parameters
    ----------
    params : RefParams
        Plant parameters.
    x0 : ndarray, shape (4,)
        Initial state ``(q1, q2, q̇1, q̇2)``.
    pressure : callable or None
        ``pressure(t, q, qd) -> (2,)`` in Pa, evaluated at every RK4 stage; None means zero.
    dt : float
        Step (s).
    duration : float
        Simulated time (s); ``round(duration/dt)`` steps.
    record_every : int, optional
        Recording period in steps (the last step is always recorded).

    Returns
    -------
    t : ndarray, shape (n,)
        Recorded times (s).
    x : ndarray, shape (n, 4)
        Recorded states.

    Raises
    ------
    FloatingPointError
        If the state becomes non-finite or bends beyond 8π.
    """

    def rhs(t: float, x: np.ndarray) -> np.ndarray:
        p = np.zeros(2) if pressure is None else np.asarray(pressure(t, x[:2], x[2:]), dtype=float)
        return np.concatenate([x[2:], forward_dynamics(params, x[:2], x[2:], p)])

    steps = round(duration / dt)
    x = np.array(x0, dtype=float)
    times, states = [0.0], [x.copy()]
    for k in range(1, steps + 1):
        x = rk4_step(rhs, (k - 1) * dt, x, dt)
        _check_state(params, x, k * dt)
        if k % record_every == 0 or k == steps:
            times.append(k * dt)
            states.append(x.copy())
    return np.array(times), np.array(states)


# --------------------------------------------------------------------------------------------
# Desired tip loop (DESIGN.md §9)
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class DesignLoop:
    """The default design loop: ``θ1 = c + a cos φ``, ``θ2 = c − a sin φ``, ``q_i = θ_i/L_i``.

    ``φ = 2π f t``; the loop of curvatures is mapped to the tip by ``h`` (an assumption,
    DESIGN.md §9).

    Parameters
    ----------
    params : RefParams
        Only ``length`` is used.
    frequency : float
        Cycles per second.
    centre, amplitude : float, optional
        ``c`` and ``a`` of the bending angles (rad).
    """

    params: RefParams
    frequency: float
    centre: float = 0.8
    amplitude: float = 0.55

    @property
    def omega(self) -> float:
        """Angular frequency ``2π f`` (rad/s)."""
        return 2.0 * math.pi * self.frequency

    def curvature(self, t):
        """The curvature loop and its phase derivatives at time ``t``.

        Parameters
        ----------
        t : float or ndarray, shape (n,)
            Time (s).

        Returns
        -------
        q, q_phi, q_phiphi : ndarray, shape (..., 2)
            ``q(φ)``, ``dq/dφ`` and ``d²q/dφ²``.
        """
        phi = self.omega * np.asarray(t, dtype=float)[..., None]
        cos, sin = np.cos(phi), np.sin(phi)
        inv = 1.0 / self.params.length
        a = self.amplitude
        q = inv * (self.centre + a * np.concatenate([cos, -sin], -1))
        q_phi = inv * a * np.concatenate([-sin, -cos], -1)
        q_phiphi = inv * a * np.concatenate([-cos, sin], -1)
        return q, q_phi, q_phiphi

    def position_velocity(self, t):
        """``x̄`` and ``x̄'`` from one complex-step evaluation of ``h`` along ``dq/dφ``.

        Parameters
        ----------
        t : float or ndarray, shape (n,)
            Time (s).

        Returns
        -------
        x, xd : ndarray, shape (..., 2)
            Desired tip position (m) and velocity (m/s).
        """
        q, q_phi, _ = self.curvature(t)
        value, d = _cs_directional(
            _tip_rule(*_key(self.params)), q, q_phi, self.params.total_length
        )
        return value[..., 0, :], self.omega * d[..., 0, :]

    def sample(self, t):
        """``x̄``, ``x̄'`` and ``x̄''`` by the chain rule.

        ``x̄' = ω J q_φ`` and ``x̄'' = ω² (J q_φφ + J̇(q, q_φ) q_φ)`` with the complex-step ``J``
        and the finite-difference ``J̇`` of this module.

        Parameters
        ----------
        t : float or ndarray, shape (n,)
            Time (s).

        Returns
        -------
        x, xd, xdd : ndarray, shape (..., 2)
            Desired tip position (m), velocity (m/s) and acceleration (m/s²).
        """
        q, q_phi, q_phiphi = self.curvature(t)
        w = self.omega
        jac = tip_jacobian(self.params, q)
        jdot = tip_jacobian_derivative(self.params, q, q_phi)
        x = tip(self.params, q)
        xd = w * np.einsum("...ak,...k->...a", jac, q_phi)
        xdd = w * w * np.einsum("...ak,...k->...a", jac, q_phiphi)
        xdd = xdd + w * w * np.einsum("...ak,...k->...a", jdot, q_phi)
        return x, xd, xdd


def design_loop(params: RefParams, t, frequency: float = 0.5):
    """Desired tip position, velocity and acceleration of the design loop at time ``t``.

    Parameters
    ----------
    params : RefParams
        Only ``length`` is used.
    t : float or ndarray, shape (n,)
        Time (s).
    frequency : float, optional
        Cycles per second.

    Returns
    -------
    x, xd, xdd : ndarray, shape (..., 2)
        See :meth:`DesignLoop.sample`.
    """
    return DesignLoop(params, frequency).sample(t)


# --------------------------------------------------------------------------------------------
# Controller (DESIGN.md §6, eqs. (4) and (5) corrected)
# --------------------------------------------------------------------------------------------


def damped_pinv(jac: np.ndarray, total_length: float, threshold: float = 0.02):
    """Damped least-squares inverse ``J⁺ = (JᵀJ + λ² I)⁻¹ Jᵀ`` with singularity-dependent λ.

    ``λ² = 0`` if ``μ_min ≥ μ_thr``, else ``μ_thr (1 − μ_min/μ_thr)²``, where ``μ_min`` is the
    smallest eigenvalue of ``JᵀJ`` and ``μ_thr = (threshold (L1 + L2)²/2)²`` (DESIGN.md §3, §6).
    ``λ²`` is C¹ in ``μ_min`` (value and slope vanish at the threshold).

    Parameters
    ----------
    jac : ndarray, shape (..., 2, 2)
        Tip Jacobians (m²).
    total_length : float
        ``L1 + L2`` (m).
    threshold : float, optional
        Relative singular-value threshold.

    Returns
    -------
    pinv : ndarray, shape (..., 2, 2)
        ``J⁺`` (1/m²).
    lambda2 : ndarray, shape (...)
        ``λ²`` (m⁴).
    mu_min : ndarray, shape (...)
        Smallest eigenvalue of ``JᵀJ`` (m⁴).
    """
    jt = np.swapaxes(jac, -1, -2)
    gram = jt @ jac
    mu_min = np.maximum(np.linalg.eigvalsh(gram)[..., 0], 0.0)
    mu_thr = (threshold * total_length**2 / 2.0) ** 2
    lambda2 = np.where(mu_min < mu_thr, mu_thr * (1.0 - mu_min / mu_thr) ** 2, 0.0)
    reg = gram + lambda2[..., None, None] * np.eye(2)
    return np.linalg.solve(reg, jt), lambda2, mu_min


def _clik_velocity(params: RefParams, path, t, qbar, kappa: float, threshold: float):
    """CLIK rate ``q̄' = J⁺(q̄) [x̄' + κ (x̄ − h(q̄))]`` for batches of (t, q̄)."""
    value, jac = _cs_jacobian(_tip_rule(*_key(params)), qbar, params.total_length)
    x, xd = path.position_velocity(t)
    u = xd + kappa * (x - value[..., 0, :])
    pinv, lambda2, mu_min = damped_pinv(jac[..., 0, :, :], params.total_length, threshold)
    return np.einsum("...ka,...a->...k", pinv, u), lambda2, mu_min, value[..., 0, :], x


def clik_rates(
    params: RefParams,
    path,
    t: float,
    qbar: np.ndarray,
    kappa: float = 10.0,
    threshold: float = 0.02,
) -> dict:
    """Reference rates of the corrected eq. (4) (DESIGN.md §6).

    ``q̄' = J⁺(q̄) [x̄' + κ (x̄ − h(q̄))]`` with the damped inverse of :func:`damped_pinv`.
    ``q̄''`` is its exact time derivative along the CLIK flow, ``(d/dτ) q̄'(q̄ + τ q̄', t + τ)``
    at 0, computed by Richardson central differences in time (step ``FD_ANGLE`` divided by the
    fastest rate among κ, ``2π f`` and the bending rate), about 1e-11 relative. It includes
    ``dλ²/dt`` and equals ``J⁻¹[x̄'' − κ²(x̄ − h)] − J⁻¹ J̇ q̄'`` where ``λ = 0``. The path's
    ``x̄''`` enters only through these differences of ``x̄'``.

    Parameters
    ----------
    params : RefParams
        The controller's model (only ``length`` is used).
    path : DesignLoop
        Anything with ``position_velocity(t) -> (x, xd)`` (batched in ``t``) and ``omega``.
    t : float
        Time (s).
    qbar : ndarray, shape (2,)
        Reference curvatures (1/m).
    kappa : float, optional
        CLIK gain κ (1/s).
    threshold : float, optional
        Singular-value threshold of the damped inverse.

    Returns
    -------
    dict
        ``qd``, ``qdd`` (2,): ``q̄'`` and ``q̄''``; ``tip`` and ``tip_desired`` (2,): ``h(q̄)``
        and ``x̄``; ``damping``: ``λ²``; ``mu_min``: smallest eigenvalue of ``JᵀJ``.
    """
    qbar = np.asarray(qbar, dtype=float)
    qd, lambda2, mu_min, h, x = _clik_velocity(params, path, t, qbar, kappa, threshold)
    rate = max(kappa, getattr(path, "omega", 0.0), float(np.max(np.abs(qd) * params.length)))
    tau = FD_ANGLE / rate * _FD_STEPS
    qs = qbar + tau[:, None] * qd
    qds = _clik_velocity(params, path, t + tau, qs, kappa, threshold)[0]
    # The steps were FD_ANGLE/rate in time: d/dt = rate · d/d(step in FD_ANGLE units).
    qdd = _fd_combine(qds, rate)
    return {
        "qd": qd,
        "qdd": qdd,
        "tip": h,
        "tip_desired": x,
        "damping": float(lambda2),
        "mu_min": float(mu_min),
    }


def computed_torque(
    model: RefParams,
    q: np.ndarray,
    qd: np.ndarray,
    qbar: np.ndarray,
    qbar_dot: np.ndarray,
    qbar_ddot: np.ndarray,
    kp: float = 100.0,
    kd: float = 100.0,
    terms=None,
):
    """The computed-torque pressure law, corrected eq. (5) (DESIGN.md §6).

    ``P = A⁻¹ (C q̇ + K q + D q̇ + G + M (q̄'' + κ_D (q̄' − q̇) + κ_P (q̄ − q)))``, saturated to
    ``[P_min, P_max]`` per segment.

    Parameters
    ----------
    model : RefParams
        The controller's model.
    q, qd : ndarray, shape (2,)
        Measured state.
    qbar, qbar_dot, qbar_ddot : ndarray, shape (2,)
        Reference.
    kp, kd : float, optional
        Gains κ_P and κ_D (1/s², 1/s).
    terms : tuple, optional
        ``(M, C, D, G)`` of ``model`` at ``(q, qd)`` if already computed.

    Returns
    -------
    pressure : ndarray, shape (2,)
        Saturated pressures (Pa).
    unsaturated : ndarray, shape (2,)
        The law before saturation (Pa).
    """
    q = np.asarray(q, dtype=float)
    qd = np.asarray(qd, dtype=float)
    m, c, d, g = dynamics_terms(model, q, qd) if terms is None else terms
    v = qbar_ddot + kd * (qbar_dot - qd) + kp * (qbar - q)
    tau = c @ qd + model.stiffness * q + d @ qd + g + m @ v
    unsaturated = tau / model.area
    return np.clip(unsaturated, model.pressure_min, model.pressure_max), unsaturated


@dataclass
class ClosedLoopResult:
    """Record of a closed-loop run (one row per recorded plant step, including t = 0).

    Attributes
    ----------
    time : ndarray, shape (n,)
        Time (s).
    q, qd : ndarray, shape (n, 2)
        Plant state.
    pressure, unsaturated : ndarray, shape (n, 2)
        Applied (saturated) and requested pressure at the recorded instants (Pa).
    qbar, qbar_dot, qbar_ddot : ndarray, shape (n, 2)
        Reference.
    tip, tip_desired : ndarray, shape (n, 2)
        Plant tip ``h(q)`` and desired tip ``x̄`` (m).
    """

    time: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    pressure: np.ndarray
    unsaturated: np.ndarray
    qbar: np.ndarray
    qbar_dot: np.ndarray
    qbar_ddot: np.ndarray
    tip: np.ndarray
    tip_desired: np.ndarray


def closed_loop(
    plant: RefParams,
    q0=None,
    qd0=None,
    *,
    model: RefParams | None = None,
    path=None,
    frequency: float = 0.5,
    dt: float = 1e-4,
    duration: float = 10.0,
    kappa: float = 10.0,
    kp: float = 100.0,
    kd: float = 100.0,
    record_every: int = 1,
) -> ClosedLoopResult:
    """Closed loop of the paper's controller on the plant, continuous-time control.

    The pressure law is evaluated at every RK4 stage with the measured stage state. The
    reference is advanced once per plant step by the second-order Taylor step
    ``q̄ ← q̄ + h q̄' + h²/2 q̄''`` from the rates at the start of the step; at a stage at
    ``t + τ`` the law uses ``q̄ + τ q̄' + τ²/2 q̄''`` and the CLIK rates evaluated there, so the
    rates at ``t + dt`` are those committed for the next step. ``q̄(0) = q0``.

    Parameters
    ----------
    plant : RefParams
        Plant parameters.
    q0, qd0 : ndarray, shape (2,), optional
        Initial state (default: at rest, straight).
    model : RefParams, optional
        The controller's model (default: the plant, sharing the dynamics evaluations).
    path : DesignLoop, optional
        Desired tip path (default: the design loop at ``frequency`` for the model's lengths).
    frequency : float, optional
        Frequency of the default path (cycles/s).
    dt : float, optional
        Plant step (s).
    duration : float, optional
        Simulated time (s).
    kappa, kp, kd : float, optional
        Gains κ, κ_P, κ_D.
    record_every : int, optional
        Recording period in plant steps.

    Returns
    -------
    ClosedLoopResult
        The record.

    Raises
    ------
    FloatingPointError
        If the plant state diverges.
    """
    model = plant if model is None else model
    shared = model is plant
    path = DesignLoop(model, frequency) if path is None else path
    q = np.zeros(2) if q0 is None else np.array(q0, dtype=float)
    qd = np.zeros(2) if qd0 is None else np.array(qd0, dtype=float)
    x = np.concatenate([q, qd])
    steps = round(duration / dt)

    def stage(t: float, xs: np.ndarray, ref: tuple):
        qs, qds = xs[:2], xs[2:]
        terms = dynamics_terms(model, qs, qds)
        pressure, unsat = computed_torque(model, qs, qds, *ref, kp=kp, kd=kd, terms=terms)
        m, c, d, g = terms if shared else dynamics_terms(plant, qs, qds)
        force = plant.area * pressure - c @ qds - plant.stiffness * qs - d @ qds - g
        return np.concatenate([qds, np.linalg.solve(m, force)]), pressure, unsat

    def reference(t: float, qbar: np.ndarray):
        r = clik_rates(model, path, t, qbar, kappa)
        return (qbar, r["qd"], r["qdd"]), r["tip_desired"]

    ref, xbar = reference(0.0, q)
    rows = []

    def record(t, x, ref, xbar, pressure, unsat):
        rows.append((t, x.copy(), pressure, unsat, *ref, tip(plant, x[:2]), xbar))

    k1, p0, u0 = stage(0.0, x, ref)
    record(0.0, x, ref, xbar, p0, u0)
    for k in range(1, steps + 1):
        t = (k - 1) * dt
        qbar, qbar_dot, qbar_ddot = ref
        half = qbar + 0.5 * dt * qbar_dot + 0.125 * dt * dt * qbar_ddot
        ref_half, _ = reference(t + 0.5 * dt, half)
        full = qbar + dt * qbar_dot + 0.5 * dt * dt * qbar_ddot
        ref_full, xbar = reference(t + dt, full)
        k2 = stage(t + 0.5 * dt, x + 0.5 * dt * k1, ref_half)[0]
        k3 = stage(t + 0.5 * dt, x + 0.5 * dt * k2, ref_half)[0]
        k4 = stage(t + dt, x + dt * k3, ref_full)[0]
        x = x + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        _check_state(plant, x, k * dt)
        ref = ref_full
        # The first stage of the next step is the law at the new state: also what is recorded.
        k1, pressure, unsat = stage(k * dt, x, ref)
        if k % record_every == 0 or k == steps:
            record(k * dt, x, ref, xbar, pressure, unsat)

    cols = list(zip(*rows, strict=True))
    arr = [np.array(c) for c in cols]
    return ClosedLoopResult(
        time=arr[0],
        q=arr[1][:, :2],
        qd=arr[1][:, 2:],
        pressure=arr[2],
        unsaturated=arr[3],
        qbar=arr[4],
        qbar_dot=arr[5],
        qbar_ddot=arr[6],
        tip=arr[7],
        tip_desired=arr[8],
    )
