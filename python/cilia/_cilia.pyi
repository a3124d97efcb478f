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
    """A run stopped early. ``partial`` holds the record so far, ``kind`` is one of
    ``'step_too_large'``, ``'diverged'``, ``'unstable'``, ``'cancelled'``, ``'controller'``,
    ``'model'``, and ``recommended_dt`` a stable step (s) where the step was the cause."""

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
    """A closed desired tip loop traversed at a frequency (immutable)."""

    @staticmethod
    def design(length: Sequence[float], frequency: float) -> TipLoop: ...
    @staticmethod
    def curvature(
        mean: Sequence[float],
        cos: Sequence[Sequence[float]],
        sin: Sequence[Sequence[float]],
        length: Sequence[float],
        frequency: float,
        phase: float = 0.0,
    ) -> TipLoop: ...
    @staticmethod
    def cartesian(
        mean: Sequence[float],
        cos: Sequence[Sequence[float]],
        sin: Sequence[Sequence[float]],
        frequency: float,
        phase: float = 0.0,
    ) -> TipLoop: ...
    def with_area_ratio(self, ratio: float) -> TipLoop: ...
    def with_frequency(self, frequency: float) -> TipLoop: ...
    def sample(self, t: F64) -> tuple[F64, F64, F64]: ...
    def points(self, n: int) -> F64: ...
    @property
    def area(self) -> float: ...
    @property
    def centroid(self) -> list[float]: ...
    @property
    def frequency(self) -> float: ...
    @property
    def period(self) -> float: ...
    @property
    def scale(self) -> float: ...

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
        loop_gain: float = 10.0,
        integral_rate: float = 20.0,
        derivative_time: float = 0.0,
        kappa: float = 10.0,
        singular_threshold: float = 0.02,
        adapt: bool | dict[str, Any] | None = None,
    ) -> None: ...
    def reset(self, t: float = 0.0, q: Any = None, qd: Any = None) -> None: ...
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
) -> list[dict[str, Any]]: ...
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
