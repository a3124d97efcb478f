"""Nothing aborts, nothing silent (issue 11): bounded memory, prompt interrupts, and for every
bad input a clean ValueError naming the argument (or a typed SimulationError), never garbage.
Includes a hypothesis property test over the public API."""

from __future__ import annotations

import math
import pickle
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from typer.testing import CliRunner

import cilia
from cilia.cli import app

runner = CliRunner()


@pytest.fixture(scope="module")
def loop(params):
    return cilia.TipLoop.design(params.length, 0.5)


# --- bounded memory ----------------------------------------------------------------------------


def test_a_record_that_would_not_fit_is_refused_before_it_starts(params, loop):
    # The issue's abort: 240 GB allocated up front for 50 000 s recorded every step.
    with pytest.raises(ValueError, match=r"record_period >= .*stream_to") as e:
        cilia.simulate(params, duration=50000.0, pressure=cilia.Trapezoid())
    assert "GB" in str(e.value)
    # An hour of closed loop recorded every 50-µs RK4 step (17 GB before): refused with the
    # period that fits.
    ctl = cilia.Controller(params, loop, "robust")
    with pytest.raises(ValueError, match="memory budget") as e:
        cilia.simulate(params, duration=3600.0, dt=5e-5, controller=ctl, control_period=1e-3)
    fits = float(str(e.value).split("record_period >= ")[1].split(" s")[0])
    assert 1e-4 < fits < 1e-2
    # The budget is configurable: 1 MB refuses a 10 s run recorded every step ...
    with pytest.raises(ValueError, match="memory budget"):
        cilia.simulate(params, duration=10.0, pressure=cilia.Trapezoid(), memory_budget=10**6)
    # ... and a batch counts all its runs.
    with pytest.raises(ValueError, match="x 8 runs"):
        cilia.simulate_batch(
            [params] * 8, duration=10.0, pressure=cilia.Trapezoid(), memory_budget=10**8
        )


def test_a_streamed_record_equals_the_in_memory_one(params, loop, tmp_path, monkeypatch):
    import cilia.stream

    monkeypatch.setattr(cilia.stream, "CHUNK_SAMPLES", 97)  # many chunks, a partial last one
    kwargs = dict(duration=4.0, dt=5e-5, control_period=1e-3, record_period=1e-3,
                  x0=[450.0, 160.0, 0.0, 0.0])  # fmt: skip
    memory = cilia.simulate(params, controller=cilia.Controller(params, loop, "robust"), **kwargs)
    path = tmp_path / "run.npy"
    streamed = cilia.simulate(
        params, controller=cilia.Controller(params, loop, "robust"), stream_to=path, **kwargs
    )
    assert isinstance(streamed.q, np.memmap) or isinstance(streamed.q.base, np.memmap)
    for name in ("time", "q", "qd", "pressure", "tip", "tip_ref", "q_ref", "saturated"):
        np.testing.assert_array_equal(np.asarray(getattr(streamed, name)), getattr(memory, name))
    a, b = streamed.metrics.to_dict(), memory.metrics.to_dict()
    for key, value in b.items():
        if isinstance(value, float):
            assert a[key] == pytest.approx(value, rel=1e-9, abs=1e-15), key
        elif isinstance(value, (list, tuple)):
            assert list(a[key]) == pytest.approx(list(value), rel=1e-9, abs=1e-15), key
        else:
            assert a[key] == value, key
    assert [p.name for p in tmp_path.iterdir()] == ["run.npy"]


# The peak resident memory of this process image (VmHWM: unlike ru_maxrss it does not inherit
# the peak of the parent that forked it).
_RSS = """
import re, sys, cilia
duration, stream = float(sys.argv[1]), sys.argv[2] or None
cilia.simulate(duration=duration, pressure=cilia.Trapezoid(period=0.5), stream_to=stream)
status = open("/proc/self/status").read()
print(int(re.search(r"VmHWM:\\s+(\\d+) kB", status).group(1)) / 1024)  # peak MB
"""


def _peak_mb(duration: float, stream: Path | None) -> float:
    out = subprocess.run(
        [sys.executable, "-c", _RSS, str(duration), str(stream or "")],
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    )
    return float(out.stdout)


@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="needs Linux's /proc")
def test_streaming_keeps_memory_constant(tmp_path):
    # 20 s recorded every 50 µs: 4e5 samples, ~130 MB held in memory (Rust record + arrays),
    # ~42 MB streamed to disk. Each run in its own process, against a 0.1-s run's peak.
    base = _peak_mb(0.1, None)
    streamed = _peak_mb(20.0, tmp_path / "r.npy") - base
    in_memory = _peak_mb(20.0, None) - base
    assert streamed < 40, f"streaming grew the process by {streamed:.0f} MB"
    assert in_memory > 100, f"in memory {in_memory:.0f} MB, streamed {streamed:.0f} MB"
    assert (tmp_path / "r.npy").stat().st_size > 30e6


# --- interrupts --------------------------------------------------------------------------------

_INTERRUPT = """
import os, signal, sys, threading, time, cilia
# A process started in the background by a shell without job control inherits SIGINT ignored;
# Ctrl-C's handler is what is tested, so install it whatever the parent did.
signal.signal(signal.SIGINT, signal.default_int_handler)
p = cilia.CiliumParams.default()
threading.Timer(0.5, lambda: os.kill(os.getpid(), signal.SIGINT)).start()
start = time.monotonic()
try:
    if sys.argv[1] == "batch":
        cilia.simulate_batch([p] * 4, duration=2000.0, pressure=cilia.Trapezoid(),
                             record_period=1.0)
    else:
        cilia.simulate(p, duration=2000.0, pressure=cilia.Trapezoid(), stream_to=sys.argv[2])
except KeyboardInterrupt:
    print("KeyboardInterrupt", time.monotonic() - start)
"""


@pytest.mark.parametrize("kind", ["batch", "stream"])
def test_ctrl_c_interrupts_batches_and_long_runs(kind, tmp_path):
    # Each run would take minutes; Ctrl-C after 0.5 s must end it with KeyboardInterrupt (not a
    # Rust PanicException), and a streamed record's temporary file must be gone.
    out = subprocess.run(
        [sys.executable, "-c", _INTERRUPT, kind, str(tmp_path / "run.npy")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 0, out.stderr
    word, elapsed = out.stdout.split()
    assert word == "KeyboardInterrupt"
    assert float(elapsed) < 30
    assert "PanicException" not in out.stderr
    assert list(tmp_path.iterdir()) == []


def test_an_external_plant_in_c_is_interruptible(params, loop):
    code = textwrap.dedent(
        """
        import os, signal, threading, cilia
        signal.signal(signal.SIGINT, signal.default_int_handler)  # whatever the parent did
        p = cilia.CiliumParams.default()
        loop = cilia.TipLoop.design(p.length, 0.5)
        class Plant:  # builtin callables only: Python never runs its signal check in here
            reset = staticmethod(lambda: ((0.0, 0.0), (0.0, 0.0)))
            step = staticmethod(lambda pr, dt: ((0.0, 0.0), (0.0, 0.0)))
        threading.Timer(0.5, lambda: os.kill(os.getpid(), signal.SIGINT)).start()
        try:
            cilia.simulate_external(Plant(), cilia.Controller(p, loop, "robust"),
                                    duration=1e6, control_period=1e-3, record_period=100.0,
                                    max_saturation=float("inf"))
        except KeyboardInterrupt:
            print("KeyboardInterrupt")
        """
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.stdout.strip() == "KeyboardInterrupt", out.stderr


# --- silent garbage ------------------------------------------------------------------------------


def test_the_issues_silent_garbage_is_refused(params, loop):
    with pytest.raises(ValueError, match="kp must be one number"):
        cilia.Controller(params, loop, "paper", kp=(1, 500))
    with pytest.raises(ValueError, match="law"):
        cilia.Controller(params, loop, None)
    with pytest.raises(ValueError, match=r"length\[0\] must be a number"):
        params.replace(length=[True, True])
    with pytest.raises(ValueError, match="length"):
        cilia.CiliumParams.from_dict({**params.to_dict(), "length": [3e-3 + 1j, 5e-3]})
    with pytest.raises(ValueError, match="real numbers"):
        cilia.Cilium(params).tip(np.array([1 + 1j, 0]))
    for period in (-1, 0, math.nan):
        with pytest.raises(ValueError, match="period must be finite and > 0"):
            cilia.simulate(params, duration=1.0, pressure=cilia.Trapezoid(), period=period)
    run = cilia.simulate(params, duration=1.0, pressure=cilia.Trapezoid())
    with pytest.raises(ValueError, match="at least 2 samples"):
        cilia.simulation.SimulationResult.from_dict(
            {k: np.asarray(v)[:1] for k, v in run.arrays().items()}
        ).metrics_over(1.0)
    for kwargs, name in (
        (dict(dt="fast"), "dt"),
        (dict(duration="x"), "duration"),
        (dict(x0="abcd"), "x0"),
        (dict(x0={"q": 1}), "x0"),
        (dict(x0=[1 + 1j, 0, 0, 0]), "x0"),
    ):
        args = {"duration": 1.0, "pressure": cilia.Trapezoid(), **kwargs}
        with pytest.raises(ValueError, match=name):
            cilia.simulate(params, **args)
    # Overflow is named as overflow, not as a singular mass matrix.
    with pytest.raises(ValueError, match="overflow"):
        cilia.Cilium(params).forward_dynamics([1e300, 1e300], [0, 0], [0, 0])
    assert np.all(np.isfinite(cilia.Cilium(params).mass_matrix([1e300, 1e300])))
    # An endless run is refused, whatever the plant.
    with pytest.raises(ValueError, match="duration"):
        cilia.simulate_external(
            object(), cilia.Controller(params, loop), duration=1e300, control_period=1e-3
        )
    # A controller slower than its reference can integrate is refused before the run.
    with pytest.raises(ValueError, match=r"control_period must be <= 0\.128"):
        cilia.simulate(
            params, duration=2.0, dt=5e-5, controller=cilia.Controller(params, loop),
            control_period=0.5,
        )  # fmt: skip


def test_an_unstable_step_along_a_closed_loop_is_not_silent(params, loop):
    # Issue 11: dt = 1e-4 passes the check at t = 0 and returned an area ratio of 1.27.
    ctl = cilia.Controller(params, loop, "robust")
    with pytest.raises(cilia.SimulationError, match="at the state reached at t =") as e:
        cilia.simulate(params, duration=10.0, dt=1e-4, controller=ctl, control_period=1e-3,
                       x0=[1.35 / params.length[0], 0.8 / params.length[1], 0, 0])  # fmt: skip
    assert e.value.kind == "step_too_large"
    assert 4e-5 < e.value.recommended_dt < 6e-5
    # It crosses process boundaries (Dask workers, multiprocessing) with what it carries.
    back = pickle.loads(pickle.dumps(e.value))
    assert type(back) is cilia.SimulationError
    assert cilia.SimulationError.__module__ == "cilia._cilia"
    assert str(back) == str(e.value)
    assert back.kind == "step_too_large"
    assert back.recommended_dt == e.value.recommended_dt
    np.testing.assert_array_equal(back.partial.q, e.value.partial.q)


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["track", "--control-rate", "1e-9"], "--control-rate"),
        (["track", "--control-rate", "1e6"], "--control-rate"),
        (["render", "x.avi", "--cycles", "100000000", "--fps", "1000"], "frames"),
        (["simulate", "--config", "."], "--config"),
        (["track", "--model", "."], "--model"),
        (["extract", "README.md", "-o", "."], "folder"),
    ],
)
def test_cli_errors_are_one_line(args, needle, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    Path("README.md").write_text("not a video")
    r = runner.invoke(app, args)
    assert r.exit_code == 2, r.output
    errors = [line for line in r.output.splitlines() if line.startswith("Error")]
    assert len(errors) == 1, r.output
    assert needle in errors[0]
    assert "Traceback" not in r.output


def test_an_unwritable_output_is_one_line(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    r = runner.invoke(app, ["simulate", "--cycles", "0.2", "-o", str(blocker / "sub")])
    assert r.exit_code == 2
    assert r.output.count("Error") == 1
    assert blocker.read_text() == "x"


# --- property test over the public API ---------------------------------------------------------

_weird = st.sampled_from(
    [0.0, -1.0, math.nan, math.inf, -math.inf, 1e300, "fast", True, 1 + 2j, None, [1.0]]
)


def _clean(error: Exception, names: tuple[str, ...]) -> None:
    message = str(error)
    assert "\n" not in message.strip() or len(message) < 2000
    assert any(n in message for n in names), f"{message!r} names none of {names}"


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    dt=st.one_of(st.sampled_from([5e-5, 2e-5, 4e-4]), _weird),
    duration=st.one_of(st.floats(0.01, 0.5), _weird),
    record_period=st.one_of(st.sampled_from([None, 1e-3, 1e-4, 3.3e-5]), _weird),
    period=st.one_of(st.sampled_from([None, 0.25]), _weird),
    x0=st.one_of(
        st.sampled_from([None, [0, 0, 0, 0], [300.0, 100.0, 5.0, -5.0], [1e300, 0, 0, 0]]),
        st.sampled_from(["abcd", {"q": 1}, [1, 2, 3], [math.nan, 0, 0, 0], [True] * 4]),
    ),
)
def test_simulate_is_clean_or_correct(params, dt, duration, record_period, period, x0):
    names = ("dt", "duration", "record_period", "period", "x0", "memory budget")
    try:
        run = cilia.simulate(
            params, duration=duration, dt=dt, pressure=cilia.Trapezoid(period=0.25),
            record_period=record_period, period=period, x0=x0,
        )  # fmt: skip
    except ValueError as e:
        _clean(e, names)
        return
    except cilia.SimulationError as e:
        kind = e.kind
        assert kind in ("step_too_large", "diverged", "unstable", "model"), str(e)  # noqa: PT017
        return
    for name, a in run.arrays().items():
        assert np.all(np.isfinite(a)), name
    assert np.all(np.abs(run.q * np.asarray(params.length)) <= 8 * math.pi)
    # dt=None is the automatic choice: the step the run says it took.
    assert run.time[-1] == pytest.approx(float(duration), abs=float(run.dt))
    m = run.metrics
    assert all(math.isfinite(v) for v in (m.swept_area, *m.peak_pressure, *m.rms_pressure))


@settings(max_examples=80, deadline=None)
@given(q=arrays(np.float64, st.sampled_from([(2,), (3, 2), (2, 3)]),
                elements=st.floats(allow_nan=True, allow_infinity=True)))  # fmt: skip
def test_the_model_is_clean_or_finite(params, q):
    model = cilia.Cilium(params)
    for method in (model.tip, model.jacobian, model.mass_matrix, model.damping_matrix):
        try:
            out = method(q)
        except ValueError as e:
            _clean(e, ("q",))
            continue
        assert np.all(np.isfinite(out))


@settings(max_examples=60, deadline=None)
@given(
    law=st.sampled_from(["paper", "robust", "magic", None, 3]),
    kp=st.one_of(
        st.none(), st.floats(0, 1e6), st.tuples(st.floats(0, 1e6), st.floats(0, 1e6)), _weird
    ),
    kappa=st.one_of(st.floats(0.1, 100), _weird),
    t=st.floats(allow_nan=True, allow_infinity=True),
    q=st.tuples(st.floats(-1e4, 1e4), st.floats(allow_nan=True, allow_infinity=True)),
)
def test_the_controller_is_clean_or_within_the_valves(params, loop, law, kp, kappa, t, q):
    try:
        ctl = cilia.Controller(params, loop, law, kp=kp, kappa=kappa)
    except ValueError as e:
        _clean(e, ("law", "kp", "kappa"))
        return
    try:
        p = ctl.step(t, np.asarray(q), np.zeros(2))
    except ValueError as e:
        _clean(e, ("t", "q", "reference"))
        return
    assert np.all(np.isfinite(p))
    assert np.all(p >= np.asarray(params.pressure_min))
    assert np.all(p <= np.asarray(params.pressure_max))


@settings(max_examples=60, deadline=None)
@given(
    field=st.sampled_from(["length", "mass", "stiffness", "area", "pressure_max", "damping"]),
    value=st.one_of(
        st.tuples(st.floats(allow_nan=True, allow_infinity=True), st.floats(1e-4, 1e-2)),
        st.sampled_from([[True, True], "3e-3", [1j, 1], 5, [[1, 2], [3]], None, [1.0, 2.0, 3.0]]),
    ),
)
def test_parameters_are_clean_or_valid(params, field, value):
    try:
        p = params.replace(**{field: value})
    except ValueError as e:
        _clean(e, (field,))
        return
    assert all(math.isfinite(v) for v in np.ravel(getattr(p, field)))
