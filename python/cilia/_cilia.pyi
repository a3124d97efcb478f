"""Type stubs of the Rust extension ``cilia._cilia`` (built by maturin from ``rust/python``).

Configurations are ``(N, 2)`` float64 arrays of curvatures (1/m); the friendlier ``(2,)`` /
``(N, 2)`` forms are in :class:`cilia.Cilium`. Parameter dicts are
:meth:`cilia.CiliumParams.to_dict` output. All errors on bad input are ``ValueError`` naming
the argument.
"""

from collections.abc import Callable, Sequence
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]
ParamsDict = dict[str, Any]

__version__: str

class SimulationError(RuntimeError):
    """A simulation stopped early.

    Raised by :func:`cilia.simulate` and :func:`cilia.simulate_external` when a run cannot
    go on (divergence, a step too large, a controller failure, ...), and by
    ``cilia._cilia.Model.advance`` when the state diverges. A subclass of
    ``RuntimeError``, built from a message like it. Bad arguments raise ``ValueError``
    instead.

    The two runners set the three attributes below; an error raised elsewhere (by
    :func:`cilia.simulate_batch` with ``on_error='raise'``, or by ``Model.advance``)
    carries only its message. When Ctrl-C or an exception in the ``progress`` callback
    stops :func:`cilia.simulate`, that original exception is raised instead, with the same
    attributes and ``kind`` ``'cancelled'``.

    Attributes
    ----------
    partial : SimulationResult or dict
        The record up to the failure: a :class:`cilia.SimulationResult` from
        :func:`cilia.simulate` and :func:`cilia.simulate_external`, the raw record dict
        from the extension's ``simulate``.
    kind : str
        Why the run stopped: ``'step_too_large'`` (``dt`` beyond the integrator's
        stability limit), ``'diverged'`` (the state became non-finite or left the
        divergence thresholds), ``'unstable'`` (diverged where the linearized closed loop
        has a growing mode: the system itself, not the step, is unstable),
        ``'controller'`` (the controller failed), ``'saturated'`` (a valve stayed
        saturated longer than ``max_saturation``), ``'model'`` (the dynamics could not be
        evaluated) or ``'cancelled'``; :func:`cilia.simulate_external` also uses
        ``'estimator'``, ``'plant'`` and ``'measurement'``.
    recommended_dt : float or None [s]
        A stable step, 80% of the RK4 stability boundary at the failing state, where the
        step was the cause (``'step_too_large'``) or could be estimated (``'diverged'``,
        ``'unstable'``); ``None`` otherwise.
    """

    partial: Any
    kind: str
    recommended_dt: float | None

def nominal_params() -> ParamsDict: ...
def validate_params(params: ParamsDict) -> None: ...
def fit_diagonal_damping(
    length: Sequence[float], drag_coefficient: float, q_max: Sequence[float]
) -> list[list[float]]: ...
def slender_body_coefficient(viscosity: float, length: float, radius: float) -> float: ...
def trapezoid_sample(trapezoid: dict[str, Any], t: F64) -> F64: ...
def trapezoid_level(trapezoid: dict[str, Any], t: F64) -> F64: ...
def trapezoid_phase(trapezoid: dict[str, Any], t: F64) -> F64: ...
def trapezoid_switch_offsets(trapezoid: dict[str, Any]) -> tuple[float, float, float, float]: ...
def trapezoid_switch_times(trapezoid: dict[str, Any], start: float, stop: float) -> F64: ...

# The per-frame kernels of cilia.vision (rust/vision_kernels.rs; their docstrings are in
# rust/python/vision.rs).
# Arrays are C-contiguous; points are (N, 2) float64 (px, or m in the model frame for the fits).
F32 = NDArray[np.float32]

def vision_outline_normals(
    raw: F64, smooth: F64 | None, tangent_weights: F64, offsets: F32
) -> tuple[F64, F64, F32, F32]: ...
def vision_edge_crossings(
    samples: F32,
    offsets: F32,
    outline: F64,
    normal: F64,
    level: float,
    local_weights: F64 | None,
    min_contrast: float,
) -> tuple[F64, float]: ...
def vision_pair_edges(
    edge: F64, edge_length: F64, other: F64, other_length: F64
) -> tuple[F64, F64, F64]: ...
def vision_fit_two_arcs(
    first: F64, second: F64, length1: float, joint: bool, iterations: int = 2
) -> tuple[tuple[float, float], tuple[float, float]]: ...
def vision_refine_two_arcs(
    first: F64,
    second: F64,
    q: tuple[float, float],
    length1: float,
    iterations: int = 2,
) -> tuple[tuple[float, float], tuple[float, float]]: ...
def vision_otsu_of_values(values: F64) -> float: ...
def vision_fit_backlight(
    values: F64, design: F64, bright: NDArray[np.bool_], iterations: int, upper: float
) -> F64 | None: ...
def vision_backlight_threshold(values: F64, design: F64) -> tuple[F64, float] | None: ...
def vision_dark_run_centroids(
    rows: F64, t0: float, step: float, predicted: float, level: float, margin: int
) -> F64: ...

class Model:
    def __init__(self, params: ParamsDict) -> None: ...
    def params_dict(self) -> ParamsDict: ...
    def tip(self, q: F64) -> F64: ...
    def jacobian(self, q: F64) -> F64: ...
    def jacobian_derivative(self, q: F64, qd: F64) -> F64: ...
    def tip_angle(self, q: F64) -> F64: ...
    def point(self, q: F64, s: F64) -> F64: ...
    def point_jacobian(self, q: F64, s: float) -> F64: ...
    def centers_of_mass(self, q: F64) -> F64: ...
    def mass_matrix(self, q: F64) -> F64: ...
    def coriolis(self, q: F64, qd: F64) -> F64: ...
    def damping_matrix(self, q: F64) -> F64: ...
    def drag_matrix(self, q: F64) -> F64: ...
    def gravity_force(self, q: F64) -> F64: ...
    def forward_dynamics(self, q: F64, qd: F64, pressure: F64) -> F64: ...
    def inverse_dynamics(self, q: F64, qd: F64, qdd: F64) -> F64: ...
    def kinetic_energy(self, q: F64, qd: F64) -> F64: ...
    def potential_energy(self, q: F64) -> F64: ...
    # The fast path of cilia.Cilium: one (2,) or a batch (N, 2) of float64 configurations,
    # the result in cilia.Cilium's shapes, or None where the general path must take over.
    def try_tip(self, q: object) -> F64 | None: ...
    def try_jacobian(self, q: object) -> F64 | None: ...
    def try_tip_angle(self, q: object) -> F64 | float | None: ...
    def try_mass_matrix(self, q: object) -> F64 | None: ...
    def try_coriolis(self, q: object, qd: object) -> F64 | None: ...
    def try_mass_and_coriolis(self, q: object, qd: object) -> F64 | None: ...
    def try_damping_matrix(self, q: object) -> F64 | None: ...
    def try_drag_matrix(self, q: object) -> F64 | None: ...
    def try_gravity_force(self, q: object) -> F64 | None: ...
    def try_forward_dynamics(self, q: object, qd: object, pressure: object) -> F64 | None: ...
    def try_inverse_dynamics(self, q: object, qd: object, qdd: object) -> F64 | None: ...
    def try_kinetic_energy(self, q: object, qd: object) -> F64 | float | None: ...
    def try_potential_energy(self, q: object) -> F64 | float | None: ...
    def stable_step(
        self, q: Sequence[float], qd: Sequence[float], pressure: Sequence[float]
    ) -> dict[str, float | bool]: ...
    def advance(
        self,
        state: Sequence[float],
        pressure: Sequence[float],
        duration: float,
        dt: float,
    ) -> tuple[float, float, float, float]: ...

class Estimator:
    """Model-based estimate of q and q' from delayed, camera-rate measurements."""

    def __init__(
        self,
        model: ParamsDict,
        *,
        position_gain: float | Sequence[float] | None = None,
        bias_gain: float | Sequence[float] | None = None,
        max_step: float = 1e-3,
        valve_time_constant: float = 0.0,
    ) -> None: ...
    def start(self, t: float, q: Any, pressure: Any = None) -> None: ...
    def update(
        self, t: float, measured_at: float | None = None, q: Any = None
    ) -> tuple[float, float, float, float]: ...
    def command(self, pressure: Any) -> None: ...
    def command_values(self, p1: float, p2: float) -> None: ...
    @property
    def last(self) -> dict[str, Any] | None: ...
    @property
    def settings(self) -> dict[str, Any]: ...

class TipLoop:
    """A closed desired tip loop traversed at a fixed frequency.

    The desired tip position is ``x̄(t) = c(φ)`` at the phase ``φ = 2π f t + φ0``, where ``c`` is
    a smooth periodic curve given in one of two ways: in curvature space and mapped to the tip by
    the kinematics ``h`` (:meth:`~cilia.TipLoop.design`, :meth:`~cilia.TipLoop.curvature`; every
    point is then the tip of some configuration), or as a truncated Fourier series of tip
    positions (:meth:`~cilia.TipLoop.cartesian`). Position, velocity and acceleration are
    analytic: what the CLIK reference of eq. (4) needs. A loop can be scaled about its area
    centroid to a requested area ratio (the paper's "approximately 10% larger" loop,
    :meth:`~cilia.TipLoop.with_area_ratio`).

    A loop may carry its curvature branch ``q_b(φ)``: the curvatures that trace it on the
    reachable side of the singular line, which a curvature-space reference follows so that it
    cannot settle on the branch that needs ``q < 0`` (negative pressure). A loop drawn in
    curvature space is its own branch; a Cartesian loop gets one from
    :meth:`~cilia.TipLoop.with_branch`.

    Loops are immutable: the ``with_*`` methods return a new loop. There is no constructor:
    build a loop with :meth:`~cilia.TipLoop.design`, :meth:`~cilia.TipLoop.curvature` or
    :meth:`~cilia.TipLoop.cartesian`. Invalid arguments raise ``ValueError`` naming the argument.

    Notes
    -----
    The default design loop is an assumption (DESIGN.md §9: the paper does not give the loop
    "originally considered in the design of the cilia"); the curvature branch is DESIGN.md §10,
    "Inverse-kinematics branch".
    """

    @staticmethod
    def design(cilium: Any, frequency: float, margin: float = 0.1) -> TipLoop:
        """The default design loop, fitted to a cilium or for two segment lengths.

        A smooth loop in bending-angle space (``θ_i = q_i L_i``) that mimics a biological beat: for
        ``φ`` in ``(0, π)`` the base segment unbends with the tip segment nearly straight (effective
        stroke), for ``φ`` in ``(π, 2π)`` it bends back with the tip segment curled (recovery
        stroke). The loop starts at phase 0 and carries its curvature branch.

        For a cilium (a :class:`cilia.CiliumParams`, or anything whose ``to_dict()`` gives its
        parameter dict), the shape is fitted inside that cilium's reach: an ellipse
        ``θ1 = c1 + r1 cos φ``, ``θ2 = c2 − r2 sin φ`` centred in each segment's quasi-static range
        ``[a_i P_min,i, a_i P_max,i] L_i / k_i`` shrunk by ``margin`` on both sides, with its radii
        reduced by bisection until the inverse dynamics at ``frequency`` needs pressures within the
        valve limits shrunk by ``margin``. The loop is then reachable at ``frequency`` and,
        since the damping pressure only grows with the frequency, at every slower one. It
        remembers the cilium: :meth:`~cilia.TipLoop.with_area_ratio` and
        :meth:`~cilia.TipLoop.with_frequency` check their results against its reach.

        For two segment lengths ``(L1, L2)`` the shape is fixed,
        ``θ1 = 0.8 + 0.55 cos φ``, ``θ2 = 0.8 − 0.55 sin φ`` (rad), ``q_i = θ_i / L_i``: both angles
        stay in ``[0.25, 1.35]`` rad, bent one way (``q > 0``) and clear of the straight pose, and
        within the ~110° that the valves' full pressure reaches on the default cilium. ``margin``
        is not used.

        Parameters
        ----------
        cilium : CiliumParams or sequence of float [m]
            The cilium to fit the loop to, or its segment lengths ``(L1, L2)`` (finite, > 0).
        frequency : float [Hz]
            Cycles per second (finite, > 0).
        margin : float, optional [-]
            Fraction of each segment's range (curvature and valve pressure) kept free on both sides,
            in ``[0, 0.45)``; used only with a cilium. Default 0.1.

        Returns
        -------
        TipLoop
            The design loop.

        Raises
        ------
        ValueError
            If an argument is out of range, the parameters are invalid, or ``frequency`` is so high
            that the damping pressure leaves no loop of useful size within the valves' range.

        Notes
        -----
        DESIGN.md §9 (the default loop is an assumption) and §10 ("Reach").
        """
    @staticmethod
    def curvature(
        mean: Sequence[float],
        cos: Sequence[Sequence[float]],
        sin: Sequence[Sequence[float]],
        length: Sequence[float],
        frequency: float,
        phase: float = 0.0,
    ) -> TipLoop:
        """A loop drawn in curvature space, mapped to the tip.

        The curvatures ``q(φ) = mean + Σ_k cos[k] cos((k+1)φ) + sin[k] sin((k+1)φ)`` are mapped to
        the tip of a cilium with segment lengths ``length`` by the kinematics ``h``, so every point
        of the loop is reachable by some configuration (not necessarily within the valves' range).
        The curvature curve is the loop's branch.

        Parameters
        ----------
        mean : sequence of float, shape (2,) [1/m]
            Mean curvatures ``(q1, q2)``.
        cos : sequence of float, shape (K, 2) [1/m]
            Cosine coefficients ``[q1, q2]`` of harmonics 1 to ``K``, ``K`` from 1 to 8.
        sin : sequence of float, shape (K, 2) [1/m]
            Sine coefficients, as many as ``cos``.
        length : sequence of float, shape (2,) [m]
            Segment lengths ``(L1, L2)`` (finite, > 0).
        frequency : float [Hz]
            Cycles per second (finite, > 0).
        phase : float, optional [rad]
            Phase ``φ0`` at ``t = 0``. Default 0.

        Returns
        -------
        TipLoop
            The loop, with its curvature branch for ``length``.

        Raises
        ------
        ValueError
            If an argument is out of range or not finite, or the loop encloses no area.
        """
    @staticmethod
    def cartesian(
        mean: Sequence[float],
        cos: Sequence[Sequence[float]],
        sin: Sequence[Sequence[float]],
        frequency: float,
        phase: float = 0.0,
    ) -> TipLoop:
        """A loop of tip positions given as a truncated Fourier series.

        ``x(φ) = mean + Σ_k cos[k] cos((k+1)φ) + sin[k] sin((k+1)φ)``. The loop has no curvature
        branch: :meth:`~cilia.TipLoop.with_branch` solves one (:class:`cilia.Controller` does so
        itself for its model's segment lengths).

        Parameters
        ----------
        mean : sequence of float, shape (2,) [m]
            Mean tip position ``(x, y)``.
        cos : sequence of float, shape (K, 2) [m]
            Cosine coefficients ``[x, y]`` of harmonics 1 to ``K``, ``K`` from 1 to 8.
        sin : sequence of float, shape (K, 2) [m]
            Sine coefficients, as many as ``cos``.
        frequency : float [Hz]
            Cycles per second (finite, > 0).
        phase : float, optional [rad]
            Phase ``φ0`` at ``t = 0``. Default 0.

        Returns
        -------
        TipLoop
            The loop, without a curvature branch.

        Raises
        ------
        ValueError
            If an argument is out of range or not finite, or the loop encloses no area.
        """
    def with_area_ratio(self, ratio: float) -> TipLoop:
        """The loop scaled about its area centroid to a multiple of its unscaled area.

        The ratio is relative to the unscaled loop, not to this one: ``with_area_ratio(1.1)`` twice
        gives a ratio of 1.1. The paper's larger loop is ``ratio ≈ 1.1``. A loop with a curvature
        branch gets the scaled loop's branch, solved from the unscaled one. A loop designed for a
        cilium (:meth:`~cilia.TipLoop.design` with parameters) refuses a ratio beyond that cilium's
        reach at the loop's frequency (pressures outside the valve limits), naming the largest ratio
        that fits.

        Parameters
        ----------
        ratio : float [-]
            Area of the new loop over that of the unscaled loop (finite, > 0). The linear
            :attr:`~cilia.TipLoop.scale` becomes ``sqrt(ratio)``.

        Returns
        -------
        TipLoop
            The scaled loop (same frequency, phase and cilium).

        Raises
        ------
        ValueError
            If ``ratio`` is not finite and > 0, the scaled loop has no single curvature branch, or
            the designed-for cilium cannot follow it.
        """
    def with_branch(self, length: Sequence[float], seed: Sequence[float]) -> TipLoop:
        """The loop with its curvature branch solved for given segment lengths.

        The inverse kinematics is solved by Newton's method at 128 phases around the loop, by
        continuation from ``seed`` at phase 0 of the curve; the solutions must stay on one side of
        the singular line (``det J`` keeps its sign) and are fitted by a Fourier series of 8
        harmonics, whose tip error is checked against the loop's size. This is what a Cartesian
        loop needs for a curvature-space reference. The seed chooses the branch: near the
        straight pose two curvature solutions reach nearly the same tip, and one of them may need
        ``q < 0``. The branch replaces any the loop had.

        Parameters
        ----------
        length : sequence of float, shape (2,) [m]
            Segment lengths ``(L1, L2)`` the branch is for.
        seed : sequence of float, shape (2,) [1/m]
            Curvatures ``(q1, q2)`` on the wanted branch whose tip is near the loop's point at
            phase 0.

        Returns
        -------
        TipLoop
            The loop with the branch (same shape, scale, frequency and phase).

        Raises
        ------
        ValueError
            If no curvatures reach the loop at some phase, the solutions cross the singular line, or
            the branch needs more than 8 harmonics.

        Notes
        -----
        DESIGN.md §10, "Inverse-kinematics branch".
        """
    def branch(self, t: F64) -> tuple[F64, F64, F64]:
        """The curvatures of the loop's branch and their rates at given times.

        Parameters
        ----------
        t : ndarray, shape (T,) [s]
            Times, a one-dimensional float64 array of finite values.

        Returns
        -------
        q : ndarray, shape (T, 2) [1/m]
            Branch curvatures ``q_b(t)``.
        qd : ndarray, shape (T, 2) [1/(m s)]
            Their first time derivatives ``q_b'(t)``.
        qdd : ndarray, shape (T, 2) [1/(m s^2)]
            Their second time derivatives ``q_b''(t)``.

        Raises
        ------
        ValueError
            If ``t`` is not finite, or the loop has no curvature branch (a Cartesian loop before
            :meth:`~cilia.TipLoop.with_branch`).
        TypeError
            If ``t`` is not a float64 ndarray.
        """
    @property
    def start_curvature(self) -> list[float] | None:
        """The curvatures where the loop starts.

        ``[q1, q2]``, a list of two floats [1/m]: the branch at ``t = 0``, so that a cilium at rest
        there starts on the loop. ``None`` when the loop has no curvature branch.
        """
    @property
    def branch_length(self) -> list[float] | None:
        """The segment lengths the loop's curvature branch is for.

        ``[L1, L2]``, a list of two floats [m], or ``None`` when the loop has no curvature branch.
        """
    def with_frequency(self, frequency: float) -> TipLoop:
        """The same loop at another frequency.

        Shape, scale, phase and branch are kept. A loop designed for a cilium refuses a frequency at
        which that cilium's valves cannot drive it (the damping pressure grows with the frequency),
        naming the largest area ratio that would fit, as :meth:`~cilia.TipLoop.with_area_ratio`
        does.

        Parameters
        ----------
        frequency : float [Hz]
            Cycles per second (finite, > 0).

        Returns
        -------
        TipLoop
            The loop at ``frequency``.

        Raises
        ------
        ValueError
            If ``frequency`` is not finite and > 0, or the designed-for cilium cannot follow the
            loop at that frequency.
        """
    def sample(self, t: F64) -> tuple[F64, F64, F64]:
        """The desired tip position, velocity and acceleration at given times.

        Parameters
        ----------
        t : ndarray, shape (T,) [s]
            Times, a one-dimensional float64 array of finite values.

        Returns
        -------
        x : ndarray, shape (T, 2) [m]
            Desired tip positions ``x̄(t)``.
        xd : ndarray, shape (T, 2) [m/s]
            Their first time derivatives ``x̄'(t)``.
        xdd : ndarray, shape (T, 2) [m/s^2]
            Their second time derivatives ``x̄''(t)``.

        Raises
        ------
        ValueError
            If ``t`` is not finite.
        TypeError
            If ``t`` is not a float64 ndarray.
        """
    def points(self, n: int) -> F64:
        """Points of the loop evenly spaced in phase over one cycle, for plots.

        The phases are ``φ = 2π k / n``, ``k = 0, ..., n − 1``, of the curve itself (the loop's
        start phase does not enter); the first point is not repeated at the end.

        Parameters
        ----------
        n : int
            Number of points, 3 to 10 000 000.

        Returns
        -------
        ndarray, shape (n, 2) [m]
            Tip positions ``(x, y)``.

        Raises
        ------
        ValueError
            If ``n`` is out of range.
        """
    @property
    def area(self) -> float:
        """The signed area the loop encloses.

        A float [m^2], positive when the loop runs counter-clockwise in the x-y plane; it includes
        the scaling of :meth:`~cilia.TipLoop.with_area_ratio`.
        """
    @property
    def centroid(self) -> list[float]:
        """The loop's area centroid.

        ``[x, y]``, a list of two floats [m]: the fixed point of the scaling in
        :meth:`~cilia.TipLoop.with_area_ratio`.
        """
    @property
    def frequency(self) -> float:
        """The frequency at which the loop is traversed.

        A float [Hz] (cycles per second).
        """
    @property
    def period(self) -> float:
        """The period of one cycle.

        A float [s], ``1 / frequency``.
        """
    @property
    def scale(self) -> float:
        """The linear scale factor about the centroid.

        A float [-], ``sqrt(ratio)`` for the area ratio of :meth:`~cilia.TipLoop.with_area_ratio`
        (1 for an unscaled loop).
        """

class Controller:
    def __init__(
        self,
        model: ParamsDict,
        path: TipLoop,
        law: Literal["paper", "robust"] = "paper",
        *,
        kp: float | Sequence[float] | None = None,
        ki: float | Sequence[float] | None = None,
        kd: float | Sequence[float] | None = None,
        loop_gain: float = 1.5,
        integral_rate: float = 15.0,
        derivative_time: float = 0.0,
        kappa: float = 10.0,
        singular_threshold: float = 0.02,
        reference: Literal["tip", "curvature"] | None = None,
        tip_learning: float | None = None,
        adapt: bool | dict[str, Any] | None = None,
    ) -> None: ...
    def reset(self, t: float = 0.0, q: Any = None, qd: Any = None) -> None: ...
    def learn_tip(self, t: float, tip: Any) -> None: ...
    @property
    def tip_correction(self) -> dict[str, Any] | None: ...
    def step(self, t: float, q: Any, qd: Any) -> F64: ...
    def step_values(
        self, t: float, q1: float, q2: float, qd1: float, qd2: float
    ) -> tuple[float, float]: ...
    @property
    def last(self) -> dict[str, Any] | None: ...
    @property
    def model(self) -> ParamsDict: ...
    @property
    def path(self) -> TipLoop: ...
    @property
    def max_interval(self) -> float: ...
    @property
    def law(self) -> str: ...
    @property
    def gains(self) -> dict[str, Any]: ...
    @property
    def adaptation(self) -> dict[str, Any] | None: ...

def simulate(
    plant: ParamsDict,
    duration: float,
    dt: float,
    *,
    controller: Controller | None = None,
    trapezoid: dict[str, Any] | None = None,
    schedule: tuple[float, float, F64, str] | None = None,
    timing: Literal["sampled", "continuous"] = "sampled",
    control_every: int = 1,
    record_every: int = 1,
    valve_time_constant: float = 0.0,
    x0: Sequence[float] | None = None,
    period: float | None = None,
    progress: Callable[[float], Any] | None = None,
    memory_budget: int = ...,
    chunk: tuple[int, Callable[[dict[str, Any]], Any]] | None = None,
    max_saturation: float = 1.0,
    integrator: Literal["rk4", "ros2"] = "rk4",
) -> dict[str, Any]: ...
def simulate_batch(
    plants: Sequence[ParamsDict],
    duration: float,
    dt: float,
    *,
    controllers: Sequence[Controller] | None = None,
    trapezoid: dict[str, Any] | None = None,
    timing: Literal["sampled", "continuous"] = "sampled",
    control_every: int = 1,
    record_every: int = 1,
    valve_time_constant: float = 0.0,
    x0: Sequence[float] | None = None,
    period: float | None = None,
    memory_budget: int = ...,
    max_saturation: float = 1.0,
    integrator: Literal["rk4", "ros2"] = "rk4",
    records: bool = True,
) -> list[dict[str, Any]]: ...
def loop_pressure_range(
    params: ParamsDict, path: TipLoop
) -> tuple[list[float], list[float]] | None: ...
def loop_largest_area_ratio(
    params: ParamsDict, path: TipLoop, margin: float, upper: float
) -> float: ...
def metrics(
    time: F64,
    tip: F64,
    pressure: F64,
    saturated: NDArray[np.bool_],
    period: float,
    *,
    tip_ref: F64 | None = None,
    desired_area: float | None = None,
    tolerance: float | None = None,
) -> dict[str, Any]: ...
