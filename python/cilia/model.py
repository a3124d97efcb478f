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

    Kinematics and dynamics of the two-segment PCC model (eq. (1) of the paper), computed by the
    Rust core. Every method accepts one configuration, shape ``(2,)``, or a batch, shape
    ``(N, 2)``, and returns arrays of the matching shape (a leading ``N`` axis only for batches).
    Units are SI (DESIGN.md §2): curvatures ``q`` in 1/m, rates in 1/(m s), pressures in Pa;
    generalized forces are therefore in N m^2.

    Parameters
    ----------
    params : CiliumParams, optional
        The cilium's parameters. Default :meth:`CiliumParams.default`.

    Attributes
    ----------
    params : CiliumParams
        The parameters the model was built from.

    Raises
    ------
    ValueError
        If ``params`` is not a :class:`cilia.CiliumParams`.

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
        """Tip position ``h(q)``.

        Parameters
        ----------
        q : array_like, shape (2,) or (N, 2) [1/m]
            Curvatures ``(q1, q2)``: one configuration or a batch of ``N``.

        Returns
        -------
        ndarray, shape (2,) or (N, 2) [m]
            Tip position ``(x, y)`` in the base frame (DESIGN.md §3).

        Raises
        ------
        ValueError
            If an argument has the wrong shape, is not real or is not finite (the message names
            it), or the result overflows.
        """
        out = self._model.try_tip(q)
        return out if out is not None else self._unary(self._model.tip, q)

    def jacobian(self, q: ArrayLike) -> Array:
        """Tip Jacobian ``J_tip = ∂h/∂q``.

        Parameters
        ----------
        q : array_like, shape (2,) or (N, 2) [1/m]
            Curvatures ``(q1, q2)``: one configuration or a batch of ``N``.

        Returns
        -------
        ndarray, shape (2, 2) or (N, 2, 2) [m^2]
            ``J[i, j] = ∂h_i/∂q_j``: rows are the tip coordinates ``(x, y)``, columns the
            curvatures.

        Raises
        ------
        ValueError
            If an argument has the wrong shape, is not real or is not finite (the message names
            it), or the result overflows.

        Notes
        -----
        ``J_tip`` is singular at the straight pose ``q = (0, 0)`` (DESIGN.md §3).
        """
        out = self._model.try_jacobian(q)
        return out if out is not None else self._unary(self._model.jacobian, q)

    def jacobian_derivative(self, q: ArrayLike, qd: ArrayLike) -> Array:
        """Time derivative ``J̇_tip`` of the tip Jacobian for curvature rates ``qd``.

        Parameters
        ----------
        q : array_like, shape (2,) or (N, 2) [1/m]
            Curvatures ``(q1, q2)``: one configuration or a batch of ``N``.
        qd : array_like, shape (2,) or (N, 2) [1/(m s)]
            Curvature rates ``(q1', q2')``, the same shape as ``q``.

        Returns
        -------
        ndarray, shape (2, 2) or (N, 2, 2) [m^2/s]
            ``J̇ = Σ_k ∂J/∂q_k · q̇_k`` (DESIGN.md §3).

        Raises
        ------
        ValueError
            If an argument has the wrong shape, is not real or is not finite (the message names
            it), or the result overflows.
        """
        return self._binary(self._model.jacobian_derivative, q, qd, "qd")

    def tip_angle(self, q: ArrayLike) -> Array | float:
        """Tip angle ``θ1 + θ2``, measured from +y toward +x.

        Parameters
        ----------
        q : array_like, shape (2,) or (N, 2) [1/m]
            Curvatures ``(q1, q2)``: one configuration or a batch of ``N``.

        Returns
        -------
        float or ndarray, shape (N,) [rad]
            ``θ1 + θ2 = q1 L1 + q2 L2``: a float for one configuration, an array for a batch.

        Raises
        ------
        ValueError
            If an argument has the wrong shape, is not real or is not finite (the message names
            it), or the result overflows.
        """
        out = self._model.try_tip_angle(q)
        if out is not None:
            return out
        out = self._unary(self._model.tip_angle, q)
        return float(out) if np.ndim(out) == 0 else out

    def point(self, q: ArrayLike, s: ArrayLike) -> Array:
        """Backbone points at arclengths ``s``.

        Parameters
        ----------
        q : array_like, shape (2,) or (N, 2) [1/m]
            Curvatures ``(q1, q2)``: one configuration or a batch of ``N``.
        s : float or array_like, shape (S,) [m]
            Arclengths from the base, within ``[0, L1 + L2]``.

        Returns
        -------
        ndarray [m]
            Points ``(x, y)`` in the base frame. Shapes: ``q (2,)`` with scalar ``s`` gives
            ``(2,)``, with ``s (S,)`` gives ``(S, 2)``; ``q (N, 2)`` gives ``(N, 2)`` or
            ``(N, S, 2)``.

        Raises
        ------
        ValueError
            If ``q`` is invalid, ``s`` is not a number or a 1-d array, or an arclength is outside
            ``[0, L1 + L2]``.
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
        """Jacobian ``∂p(s)/∂q`` of the backbone point at arclength ``s``.

        Parameters
        ----------
        q : array_like, shape (2,) or (N, 2) [1/m]
            Curvatures ``(q1, q2)``: one configuration or a batch of ``N``.
        s : float [m]
            Arclength from the base, within ``[0, L1 + L2]``.

        Returns
        -------
        ndarray, shape (2, 2) or (N, 2, 2) [m^2]
            ``J[i, j] = ∂p_i/∂q_j``.

        Raises
        ------
        ValueError
            If ``q`` is invalid or ``s`` is outside ``[0, L1 + L2]``.
        """
        arr, single = as_configurations(q, "q")
        out = self._model.point_jacobian(arr, float(s))
        return out[0] if single else out

    def centers_of_mass(self, q: ArrayLike) -> Array:
        """Centres of mass of the two arcs.

        Parameters
        ----------
        q : array_like, shape (2,) or (N, 2) [1/m]
            Curvatures ``(q1, q2)``: one configuration or a batch of ``N``.

        Returns
        -------
        ndarray, shape (2, 2) or (N, 2, 2) [m]
            Indexed ``(segment, xy)`` (after the batch axis), in the base frame.

        Raises
        ------
        ValueError
            If an argument has the wrong shape, is not real or is not finite (the message names
            it), or the result overflows.

        Notes
        -----
        The geometric centre of mass of each arc, where the lumped mass model puts the segment's
        mass (DESIGN.md §4); not the chord midpoint.
        """
        return self._unary(self._model.centers_of_mass, q)

    # --- dynamics ----------------------------------------------------------------------------
    def mass_matrix(self, q: ArrayLike) -> Array:
        """Generalized mass matrix ``M(q)``.

        Parameters
        ----------
        q : array_like, shape (2,) or (N, 2) [1/m]
            Curvatures ``(q1, q2)``: one configuration or a batch of ``N``.

        Returns
        -------
        ndarray, shape (2, 2) or (N, 2, 2) [kg m^4]
            ``M = Σ_i m_i J_ciᵀ J_ci + I_i J_ωiᵀ J_ωi`` of the lumped mass model (DESIGN.md §4).

        Raises
        ------
        ValueError
            If an argument has the wrong shape, is not real or is not finite (the message names
            it), or the result overflows.
        """
        out = self._model.try_mass_matrix(q)
        return out if out is not None else self._unary(self._model.mass_matrix, q)

    def coriolis(self, q: ArrayLike, qd: ArrayLike) -> Array:
        """Coriolis and centrifugal matrix ``C(q, q̇)``, from the Christoffel symbols of ``M``.

        Parameters
        ----------
        q : array_like, shape (2,) or (N, 2) [1/m]
            Curvatures ``(q1, q2)``: one configuration or a batch of ``N``.
        qd : array_like, shape (2,) or (N, 2) [1/(m s)]
            Curvature rates ``(q1', q2')``, the same shape as ``q``.

        Returns
        -------
        ndarray, shape (2, 2) or (N, 2, 2) [kg m^4/s]
            ``C``, so that ``C q̇`` is a generalized force in N m^2 and ``Ṁ - 2C`` is
            skew-symmetric (DESIGN.md §4).

        Raises
        ------
        ValueError
            If an argument has the wrong shape, is not real or is not finite (the message names
            it), or the result overflows.
        """
        out = self._model.try_coriolis(q, qd)
        return out if out is not None else self._binary(self._model.coriolis, q, qd, "qd")

    def mass_and_coriolis(self, q: ArrayLike, qd: ArrayLike) -> tuple[Array, Array]:
        """``M(q)`` and ``C(q, q̇)`` together, from one evaluation of ``M`` and its gradient.

        ``C`` needs both, so this is half the work of calling :meth:`mass_matrix` and
        :meth:`coriolis`.

        Parameters
        ----------
        q : array_like, shape (2,) or (N, 2) [1/m]
            Curvatures ``(q1, q2)``: one configuration or a batch of ``N``.
        qd : array_like, shape (2,) or (N, 2) [1/(m s)]
            Curvature rates ``(q1', q2')``, the same shape as ``q``.

        Returns
        -------
        mass : ndarray, shape (2, 2) or (N, 2, 2) [kg m^4]
            ``M(q)``.
        coriolis : ndarray, shape (2, 2) or (N, 2, 2) [kg m^4/s]
            ``C(q, q̇)``.

        Raises
        ------
        ValueError
            If an argument has the wrong shape, is not real or is not finite (the message names
            it), or the result overflows.
        """
        out = self._model.try_mass_and_coriolis(q, qd)
        if out is None:
            return self.mass_matrix(q), self.coriolis(q, qd)
        return (out[0], out[1]) if out.ndim == 3 else (out[:, 0], out[:, 1])

    def damping_matrix(self, q: ArrayLike) -> Array:
        """Generalized damping matrix ``D(q)`` of the configured damping model.

        Parameters
        ----------
        q : array_like, shape (2,) or (N, 2) [1/m]
            Curvatures ``(q1, q2)``: one configuration or a batch of ``N``.

        Returns
        -------
        ndarray, shape (2, 2) or (N, 2, 2) [N s m^3]
            ``diag(d_1(q_1), d_2(q_2))`` for ``damping_model='diagonal'`` (eq. 2); the full drag
            matrix (:meth:`drag_matrix`) for ``'full_drag'``.

        Raises
        ------
        ValueError
            If an argument has the wrong shape, is not real or is not finite (the message names
            it), or the result overflows.
        """
        out = self._model.try_damping_matrix(q)
        return out if out is not None else self._unary(self._model.damping_matrix, q)

    def drag_matrix(self, q: ArrayLike) -> Array:
        """Full drag matrix ``d ∫ J_sᵀ J_s ds``, whatever the damping model.

        Parameters
        ----------
        q : array_like, shape (2,) or (N, 2) [1/m]
            Curvatures ``(q1, q2)``: one configuration or a batch of ``N``.

        Returns
        -------
        ndarray, shape (2, 2) or (N, 2, 2) [N s m^3]
            ``D_full(q)`` of the resistive-force model over the whole backbone (DESIGN.md §5).

        Raises
        ------
        ValueError
            If an argument has the wrong shape, is not real or is not finite (the message names
            it), or the result overflows.
        """
        out = self._model.try_drag_matrix(q)
        return out if out is not None else self._unary(self._model.drag_matrix, q)

    def gravity_force(self, q: ArrayLike) -> Array:
        """Generalized buoyant gravity force ``G(q)``.

        Parameters
        ----------
        q : array_like, shape (2,) or (N, 2) [1/m]
            Curvatures ``(q1, q2)``: one configuration or a batch of ``N``.

        Returns
        -------
        ndarray, shape (2,) or (N, 2) [N m^2]
            ``G(q)`` with buoyancy, ``(ρ_body - ρ_fluid) g``; zero unless gravity is set.

        Raises
        ------
        ValueError
            If an argument has the wrong shape, is not real or is not finite (the message names
            it), or the result overflows.
        """
        out = self._model.try_gravity_force(q)
        return out if out is not None else self._unary(self._model.gravity_force, q)

    def forward_dynamics(self, q: ArrayLike, qd: ArrayLike, pressure: ArrayLike) -> Array:
        """Accelerations ``q̈`` for a state ``(q, q̇)`` and pressures.

        Parameters
        ----------
        q : array_like, shape (2,) or (N, 2) [1/m]
            Curvatures ``(q1, q2)``: one configuration or a batch of ``N``.
        qd : array_like, shape (2,) or (N, 2) [1/(m s)]
            Curvature rates ``(q1', q2')``, the same shape as ``q``.
        pressure : array_like, shape (2,) or (N, 2) [Pa]
            Gauge pressures ``(P1, P2)``, the same shape as ``q``.

        Returns
        -------
        ndarray, shape (2,) or (N, 2) [1/(m s^2)]
            ``q̈`` solving eq. (1), ``M q̈ = A P - C q̇ - K q - D q̇ - G``.

        Raises
        ------
        ValueError
            If an argument has the wrong shape, is not real or is not finite (the message names
            it), or the result overflows.
        """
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
        """Generalized force ``A P = M q̈ + C q̇ + K q + D q̇ + G`` that produces ``q̈``.

        Parameters
        ----------
        q : array_like, shape (2,) or (N, 2) [1/m]
            Curvatures ``(q1, q2)``: one configuration or a batch of ``N``.
        qd : array_like, shape (2,) or (N, 2) [1/(m s)]
            Curvature rates ``(q1', q2')``, the same shape as ``q``.
        qdd : array_like, shape (2,) or (N, 2) [1/(m s^2)]
            Curvature accelerations ``(q1'', q2'')``, the same shape as ``q``.

        Returns
        -------
        ndarray, shape (2,) or (N, 2) [N m^2]
            The generalized actuation force ``A P``.

        Raises
        ------
        ValueError
            If an argument has the wrong shape, is not real or is not finite (the message names
            it), or the result overflows.
        """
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
        """Pressures that produce ``q̈`` at ``(q, q̇)``: inverse dynamics over ``a_i``.

        Parameters
        ----------
        q : array_like, shape (2,) or (N, 2) [1/m]
            Curvatures ``(q1, q2)``: one configuration or a batch of ``N``.
        qd : array_like, shape (2,) or (N, 2) [1/(m s)]
            Curvature rates ``(q1', q2')``, the same shape as ``q``.
        qdd : array_like, shape (2,) or (N, 2) [1/(m s^2)]
            Curvature accelerations ``(q1'', q2'')``, the same shape as ``q``.

        Returns
        -------
        ndarray, shape (2,) or (N, 2) [Pa]
            ``(A P)_i / a_i`` from :meth:`inverse_dynamics`, not clipped to the valve limits.

        Raises
        ------
        ValueError
            If an argument has the wrong shape, is not real or is not finite (the message names
            it), or the result overflows.
        """
        return self.inverse_dynamics(q, qd, qdd) / np.asarray(self.params.area)

    def kinetic_energy(self, q: ArrayLike, qd: ArrayLike) -> Array | float:
        """Kinetic energy ``½ q̇ᵀ M q̇``.

        Parameters
        ----------
        q : array_like, shape (2,) or (N, 2) [1/m]
            Curvatures ``(q1, q2)``: one configuration or a batch of ``N``.
        qd : array_like, shape (2,) or (N, 2) [1/(m s)]
            Curvature rates ``(q1', q2')``, the same shape as ``q``.

        Returns
        -------
        float or ndarray, shape (N,) [J]
            A float for one configuration, an array for a batch.

        Raises
        ------
        ValueError
            If an argument has the wrong shape, is not real or is not finite (the message names
            it), or the result overflows.
        """
        out = self._model.try_kinetic_energy(q, qd)
        if out is not None:
            return out
        out = self._binary(self._model.kinetic_energy, q, qd, "qd")
        return float(out) if np.ndim(out) == 0 else out

    def potential_energy(self, q: ArrayLike) -> Array | float:
        """Elastic plus buoyant gravity potential energy.

        Parameters
        ----------
        q : array_like, shape (2,) or (N, 2) [1/m]
            Curvatures ``(q1, q2)``: one configuration or a batch of ``N``.

        Returns
        -------
        float or ndarray, shape (N,) [J]
            Elastic ``½ qᵀ K q`` plus the buoyancy-corrected gravity term (zero without gravity): a
            float for one configuration, an array for a batch.

        Raises
        ------
        ValueError
            If an argument has the wrong shape, is not real or is not finite (the message names
            it), or the result overflows.
        """
        out = self._model.try_potential_energy(q)
        if out is not None:
            return out
        out = self._unary(self._model.potential_energy, q)
        return float(out) if np.ndim(out) == 0 else out

    def stable_step(
        self, q: ArrayLike, qd: ArrayLike = (0.0, 0.0), pressure: ArrayLike = (0.0, 0.0)
    ) -> dict[str, float | bool]:
        """RK4 stability estimate at one state, from the eigenvalues of the linearized dynamics.

        Parameters
        ----------
        q : array_like, shape (2,) [1/m]
            Curvatures ``(q1, q2)``.
        qd : array_like, shape (2,), optional [1/(m s)]
            Curvature rates. Default ``(0.0, 0.0)``.
        pressure : array_like, shape (2,), optional [Pa]
            Pressures, held constant. Default ``(0.0, 0.0)``.

        Returns
        -------
        dict
            ``boundary`` (float, s): the largest RK4 step on the stability boundary of the stiffest
            decaying mode; ``recommended`` (float, s): ``0.8 * boundary``, the step to use;
            ``fastest_rate`` (float, 1/s): the magnitude of the stiffest eigenvalue;
            ``has_growing_mode`` (bool): True when some mode grows (positive real part), so that
            the physics, not the step, is unstable.

        Raises
        ------
        ValueError
            If an argument is invalid or the linearization is not finite.
        """
        q_arr, _ = as_configurations(q, "q")
        v, _ = as_configurations(qd, "qd")
        p, _ = as_configurations(pressure, "pressure")
        return self._model.stable_step(tuple(q_arr[0]), tuple(v[0]), tuple(p[0]))
