"""``cilia.Cilium``: the model's kinematics and dynamics, computed in Rust.

Every method accepts one configuration ``(2,)`` or a batch ``(N, 2)`` and returns arrays of the
matching shape (a leading ``N`` axis only for batches). Conventions (DESIGN.md §2): base at the
origin, base tangent along +y, ``q_i`` is the curvature of segment ``i`` in 1/m and ``q > 0``
bends toward +x.

Float64 arrays of those shapes are read in place by the core's fast path (``try_`` methods of
``_cilia.Model``, ``rust/python/fast_path.rs``), which evaluates and writes the result in one
pass; anything else (lists, other dtypes, bad shapes or values) takes the general path below,
which converts it or raises the error naming the argument. Both give the same numbers.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cilia import _cilia
from cilia.params import CiliumParams

Array = NDArray[np.float64]


def as_configurations(value: ArrayLike, name: str) -> tuple[Array, bool]:
    """``value`` as a C-contiguous float64 ``(N, 2)`` array, and whether it was a single ``(2,)``.

    Raises ``ValueError`` naming the argument for a wrong shape, a non-numeric dtype or
    non-finite entries.
    """
    try:
        raw = np.asarray(value)
    except Exception as e:  # ragged lists and the like
        raise ValueError(f"{name} must be an array of shape (2,) or (N, 2): {e}") from None
    if raw.dtype.kind not in "iuf":  # booleans and complex numbers are not curvatures
        raise ValueError(f"{name} must be real numbers, got dtype {raw.dtype}")
    arr = np.ascontiguousarray(raw, dtype=np.float64)
    if arr.shape == (2,):
        single = True
        arr = arr.reshape(1, 2)
    elif arr.ndim == 2 and arr.shape[1] == 2:
        single = False
    else:
        raise ValueError(f"{name} must have shape (2,) or (N, 2), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite (no NaN or inf)")
    return arr, single


def _finite(out: Any, names: str) -> Any:
    """Model outputs are finite for in-range inputs; huge ones overflow (|q| ~ 1e300)."""
    if not np.all(np.isfinite(out)):
        raise ValueError(f"{names} out of the model's range: the result overflows")
    return out


def _match(name: str, arr: Array, single: bool, n: int, ref_single: bool) -> Array:
    if single != ref_single or arr.shape[0] != n:
        raise ValueError(f"{name} must have the same shape as q, got {arr.shape} for {n} rows")
    return arr


class Cilium:
    """The model of one cilium (immutable).

    Parameters
    ----------
    params : CiliumParams, optional
        Defaults to :meth:`CiliumParams.default`.

    Examples
    --------
    >>> import numpy as np, cilia
    >>> c = cilia.Cilium()
    >>> c.tip([0.0, 0.0])  # straight: the tip is at (0, L1 + L2)
    array([0.   , 0.008])
    """

    def __init__(self, params: CiliumParams | None = None) -> None:
        self.params = params if params is not None else CiliumParams.default()
        if not isinstance(self.params, CiliumParams):
            raise ValueError("params must be a cilia.CiliumParams")
        self._model = _cilia.Model(self.params.to_dict())

    def __repr__(self) -> str:
        return f"Cilium(length={self.params.length}, damping_model={self.params.damping_model!r})"

    # --- helpers -----------------------------------------------------------------------------
    def _unary(self, fn: Any, q: ArrayLike) -> Array:
        arr, single = as_configurations(q, "q")
        out = _finite(fn(arr), "q")
        return out[0] if single else out

    def _binary(self, fn: Any, q: ArrayLike, other: ArrayLike, name: str) -> Array:
        arr, single = as_configurations(q, "q")
        o, o_single = as_configurations(other, name)
        _match(name, o, o_single, arr.shape[0], single)
        out = _finite(fn(arr, o), f"q or {name}")
        return out[0] if single else out

    # --- kinematics --------------------------------------------------------------------------
    def tip(self, q: ArrayLike) -> Array:
        """Tip position ``h(q)`` (m): ``(2,)`` or ``(N, 2)``."""
        out = self._model.try_tip(q)
        return out if out is not None else self._unary(self._model.tip, q)

    def jacobian(self, q: ArrayLike) -> Array:
        """Tip Jacobian ``∂h/∂q`` (m^2): ``(2, 2)`` or ``(N, 2, 2)``."""
        out = self._model.try_jacobian(q)
        return out if out is not None else self._unary(self._model.jacobian, q)

    def jacobian_derivative(self, q: ArrayLike, qd: ArrayLike) -> Array:
        """``J̇_tip`` for rates ``qd``: ``(2, 2)`` or ``(N, 2, 2)``."""
        return self._binary(self._model.jacobian_derivative, q, qd, "qd")

    def tip_angle(self, q: ArrayLike) -> Array | float:
        """Tip angle ``θ1 + θ2`` (rad) from +y toward +x."""
        out = self._model.try_tip_angle(q)
        if out is not None:
            return out
        out = self._unary(self._model.tip_angle, q)
        return float(out) if np.ndim(out) == 0 else out

    def point(self, q: ArrayLike, s: ArrayLike) -> Array:
        """Backbone points at arclengths ``s`` (m, within ``[0, L1 + L2]``).

        Shapes: ``q (2,)`` with scalar ``s`` → ``(2,)``; with ``s (S,)`` → ``(S, 2)``;
        ``q (N, 2)`` → ``(N, 2)`` or ``(N, S, 2)``.
        """
        arr, single = as_configurations(q, "q")
        s_arr = np.atleast_1d(np.asarray(s, dtype=np.float64))
        if s_arr.ndim != 1:
            raise ValueError(f"s must be a number or a 1-d array, got shape {np.shape(s)}")
        out = self._model.point(arr, np.ascontiguousarray(s_arr))
        if np.ndim(s) == 0:
            out = out[:, 0, :]
        return out[0] if single else out

    def point_jacobian(self, q: ArrayLike, s: float) -> Array:
        """``∂p(s)/∂q`` of the backbone point at arclength ``s``: ``(2, 2)`` or ``(N, 2, 2)``."""
        arr, single = as_configurations(q, "q")
        out = self._model.point_jacobian(arr, float(s))
        return out[0] if single else out

    def centers_of_mass(self, q: ArrayLike) -> Array:
        """Centres of mass of the two arcs: ``(2, 2)`` (segment, xy) or ``(N, 2, 2)``."""
        return self._unary(self._model.centers_of_mass, q)

    # --- dynamics ----------------------------------------------------------------------------
    def mass_matrix(self, q: ArrayLike) -> Array:
        """``M(q)`` (kg m^4): ``(2, 2)`` or ``(N, 2, 2)``."""
        out = self._model.try_mass_matrix(q)
        return out if out is not None else self._unary(self._model.mass_matrix, q)

    def coriolis(self, q: ArrayLike, qd: ArrayLike) -> Array:
        """``C(q, q̇)`` from the Christoffel symbols of ``M``."""
        out = self._model.try_coriolis(q, qd)
        return out if out is not None else self._binary(self._model.coriolis, q, qd, "qd")

    def mass_and_coriolis(self, q: ArrayLike, qd: ArrayLike) -> tuple[Array, Array]:
        """``M(q)`` and ``C(q, q̇)`` together, from one evaluation of ``M`` and its gradient
        (``C`` needs both): each ``(2, 2)`` or ``(N, 2, 2)``; half the work of two calls."""
        out = self._model.try_mass_and_coriolis(q, qd)
        if out is None:
            return self.mass_matrix(q), self.coriolis(q, qd)
        return (out[0], out[1]) if out.ndim == 3 else (out[:, 0], out[:, 1])

    def damping_matrix(self, q: ArrayLike) -> Array:
        """``D(q)`` of the configured damping model (N s m^3)."""
        out = self._model.try_damping_matrix(q)
        return out if out is not None else self._unary(self._model.damping_matrix, q)

    def drag_matrix(self, q: ArrayLike) -> Array:
        """The full drag matrix ``d ∫ J_sᵀ J_s ds`` (whatever the damping model)."""
        out = self._model.try_drag_matrix(q)
        return out if out is not None else self._unary(self._model.drag_matrix, q)

    def gravity_force(self, q: ArrayLike) -> Array:
        """Generalized buoyant gravity force ``G(q)`` (N m^2)."""
        out = self._model.try_gravity_force(q)
        return out if out is not None else self._unary(self._model.gravity_force, q)

    def forward_dynamics(self, q: ArrayLike, qd: ArrayLike, pressure: ArrayLike) -> Array:
        """Accelerations ``q̈`` (1/(m s^2)) for state ``(q, q̇)`` and pressures (Pa)."""
        out = self._model.try_forward_dynamics(q, qd, pressure)
        if out is not None:
            return out
        arr, single = as_configurations(q, "q")
        v, vs = as_configurations(qd, "qd")
        p, ps = as_configurations(pressure, "pressure")
        _match("qd", v, vs, arr.shape[0], single)
        _match("pressure", p, ps, arr.shape[0], single)
        out = self._model.forward_dynamics(arr, v, p)
        return out[0] if single else out

    def inverse_dynamics(self, q: ArrayLike, qd: ArrayLike, qdd: ArrayLike) -> Array:
        """Generalized force ``A P = M q̈ + C q̇ + K q + D q̇ + G`` (N m^2)."""
        out = self._model.try_inverse_dynamics(q, qd, qdd)
        if out is not None:
            return out
        arr, single = as_configurations(q, "q")
        v, vs = as_configurations(qd, "qd")
        a, as_ = as_configurations(qdd, "qdd")
        _match("qd", v, vs, arr.shape[0], single)
        _match("qdd", a, as_, arr.shape[0], single)
        out = self._model.inverse_dynamics(arr, v, a)
        return out[0] if single else out

    def pressure_for(self, q: ArrayLike, qd: ArrayLike, qdd: ArrayLike) -> Array:
        """Pressures (Pa) that produce ``q̈`` at ``(q, q̇)``: inverse dynamics over ``a_i``."""
        return self.inverse_dynamics(q, qd, qdd) / np.asarray(self.params.area)

    def kinetic_energy(self, q: ArrayLike, qd: ArrayLike) -> Array | float:
        """Kinetic energy ``½ q̇ᵀ M q̇`` (J)."""
        out = self._model.try_kinetic_energy(q, qd)
        if out is not None:
            return out
        out = self._binary(self._model.kinetic_energy, q, qd, "qd")
        return float(out) if np.ndim(out) == 0 else out

    def potential_energy(self, q: ArrayLike) -> Array | float:
        """Elastic plus buoyant gravity potential energy (J)."""
        out = self._model.try_potential_energy(q)
        if out is not None:
            return out
        out = self._unary(self._model.potential_energy, q)
        return float(out) if np.ndim(out) == 0 else out

    def stable_step(
        self, q: ArrayLike, qd: ArrayLike = (0.0, 0.0), pressure: ArrayLike = (0.0, 0.0)
    ) -> dict[str, float | bool]:
        """RK4 stability estimate at one state (``boundary``, ``recommended`` dt in s, ...)."""
        q_arr, _ = as_configurations(q, "q")
        v, _ = as_configurations(qd, "qd")
        p, _ = as_configurations(pressure, "pressure")
        return self._model.stable_step(tuple(q_arr[0]), tuple(v[0]), tuple(p[0]))
