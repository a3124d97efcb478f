"""Population sweeps on Dask: the spec (deterministic plants, clear errors before any work), a
2-worker local cluster equal to a serial run of the same plants, resume after an interrupted run
and after a lost worker, and the yield statistics against their definitions. Needs the sweep
extra (Dask distributed, PyArrow)."""

from __future__ import annotations

import math
import os
import threading
import time

import numpy as np
import pytest

import cilia
from cilia._io import OutputError

# Set CILIA_REQUIRE_EXTRAS=1 (CI does) to turn a missing Dask or PyArrow into a failure.
if os.environ.get("CILIA_REQUIRE_EXTRAS") != "1":
    pytest.importorskip("distributed")
    pytest.importorskip("pyarrow")
import distributed

from cilia.population import (
    COLUMNS,
    Spread,
    SweepSpec,
    chunk_keys,
    load_results,
    local_cluster,
    run_chunk,
    run_serial,
    sensitivities,
    sweep,
    wilson_interval,
    yield_curves,
)


def tiny(**overrides) -> SweepSpec:
    """A sweep small enough for CI: 2 s loops at 1 cycle/s, 6 plants in chunks of 3."""
    settings = dict(
        spreads=(0.05, 0.3),
        plants=6,
        chunk=3,
        laws=("open_loop", "robust"),
        frequencies=(1.0,),
        cycles=2.0,
        seed=3,
        name="tiny",
    )
    settings.update(overrides)
    return SweepSpec(**settings)


@pytest.fixture(scope="module")
def cluster():
    with local_cluster(2) as c, distributed.Client(c) as client:
        yield c, client


@pytest.fixture(scope="module")
def serial():
    return run_serial(tiny())


def _same_rows(a, b):
    for c in COLUMNS:
        x, y = np.asarray(a[c]), np.asarray(b[c])
        if x.dtype.kind == "f":
            np.testing.assert_array_equal(x, y, err_msg=c)
        else:
            assert list(x) == list(y), c


# -- the spec -----------------------------------------------------------------------------


def test_plant_i_is_the_same_in_any_chunking_and_scales_with_the_spread():
    a = tiny()
    b = tiny(chunk=1, plants=10)
    for i in range(6):
        assert a.factors(0, i) == b.factors(0, i)
        # Common random numbers: the same draws at every spread, deviations ∝ spread.
        f1, f2 = a.factors(0, i)["stiffness"], a.factors(1, i)["stiffness"]
        np.testing.assert_allclose((np.array(f2) - 1) / (np.array(f1) - 1), 0.3 / 0.05)
    assert a.plant(1, 2).stiffness[0] == pytest.approx(
        a.base.stiffness[0] * a.factors(1, 2)["stiffness"][0]
    )
    # Different plants and seeds differ.
    assert a.factors(0, 0) != a.factors(0, 1)
    assert tiny(seed=4).factors(0, 0) != a.factors(0, 0)


def test_distributions_have_the_stated_spread_and_correlation():
    n = 4000
    for dist, check in (
        ("normal", lambda f: np.std(f - 1)),
        ("uniform", lambda f: np.std(f - 1)),
        ("lognormal", lambda f: np.std(np.log(f))),
    ):
        spec = SweepSpec(
            parameters={"stiffness": Spread(dist, correlation=0.6)}, spreads=(0.1,), plants=n
        )
        f = np.array([spec.factors(0, i)["stiffness"] for i in range(n)])
        assert check(f[:, 0]) == pytest.approx(0.1, rel=0.05), dist
        if dist == "uniform":
            assert np.abs(f - 1).max() <= 0.1 * math.sqrt(3) + 1e-12
        assert np.corrcoef(f[:, 0], f[:, 1])[0, 1] == pytest.approx(0.6, abs=0.06), dist


def test_a_length_spread_rebuilds_the_plant_from_the_geometry():
    spec = tiny(parameters={"length": Spread(), "stiffness": Spread()})
    base = spec.base
    for i in range(4):
        f = spec.factors(1, i)
        p = spec.plant(1, i)
        np.testing.assert_allclose(p.length, np.multiply(base.length, f["length"]), rtol=1e-15)
        # k = E I L at the same cross-section, times the stiffness factor drawn on top.
        np.testing.assert_allclose(
            p.stiffness,
            np.multiply(base.stiffness, np.multiply(f["length"], f["stiffness"])),
            rtol=1e-12,
        )
        # The mass of a uniform cylinder goes with its length.
        np.testing.assert_allclose(p.mass, np.multiply(base.mass, f["length"]), rtol=1e-12)
    with pytest.raises(ValueError, match="base must be the default cilium"):
        tiny(parameters={"length": Spread()}, base=base.scaled(stiffness=1.1))


@pytest.mark.parametrize(
    ("settings", "message"),
    [
        (dict(parameters={"youngs_modulus": Spread()}), "unknown parameter"),
        (dict(spreads=(0.1, -0.2)), "spreads must be finite and >= 0"),
        (dict(spreads=()), "spreads is empty"),
        (dict(frequencies=()), "frequencies is empty"),
        (dict(laws=("robust", "pid")), "unknown law"),
        (dict(laws=()), "laws: give at least one"),
        (dict(plants=0), "plants must be an integer >= 1"),
        (dict(parameters={"area": Spread("cauchy")}), "distribution must be one of"),
        (dict(parameters={"area": Spread(correlation=2.0)}), "correlation must be in"),
        (dict(record_period=1.5e-3), "whole multiple of control_period"),
        (dict(max_saturation=0.0), "max_saturation must be > 0"),
        (dict(control_period=0.2, record_period=0.2), "control_period must be <= 0.1 s"),
    ],
)
def test_a_bad_spec_is_a_clear_error_before_any_work(settings, message):
    with pytest.raises(ValueError, match=message):
        tiny(**settings)


def test_the_toml_spec_reads_as_the_python_one(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(
        'name = "t"\nspreads = [0.05, 0.3]\nplants = 6\nchunk = 3\nlaws = ["open_loop", "robust"]\n'
        'cycles = 2.0\nseed = 3\n[parameters]\nstiffness = "normal"\n'
        'area = { distribution = "normal" }\ndamping = { distribution = "normal" }\n'
    )
    assert SweepSpec.load(path).to_dict() == tiny(name="t").to_dict()
    path.write_text("plants = 6\ncolour = 'red'\n")
    with pytest.raises(ValueError, match="unknown sweep setting"):
        SweepSpec.load(path)
    with pytest.raises(ValueError, match="does not exist"):
        SweepSpec.load(tmp_path / "missing.toml")


# -- a chunk equals a serial simulate_batch of the same plants --------------------------


def test_a_chunk_is_a_batch_of_the_specs_plants():
    spec = tiny()
    key = chunk_keys(spec)[-1]  # robust law, the largest spread, plants 3..5
    rows = run_chunk(spec, key)
    plants = [spec.plant(key.spread, i) for i in range(key.start, key.stop)]
    path = cilia.TipLoop.design(spec.base.length, 1.0)
    out = cilia.simulate_batch(
        plants,
        controllers=[
            cilia.Controller(spec.base, path, "robust", check_reach=False) for _ in plants
        ],
        duration=2.0,
        control_period=1e-3,
        record_period=2e-3,
        period=1.0,
        x0=[1.35 / spec.base.length[0], 0.8 / spec.base.length[1], 0.0, 0.0],
        max_saturation=math.inf,
    )
    areas = [m.swept_area for m in out["metrics"]]
    np.testing.assert_array_equal(rows["swept_area"], areas)
    np.testing.assert_array_equal(rows["area_fraction"], np.array(areas) / path.area)
    assert list(rows["plant"]) == [3, 4, 5]
    assert set(rows["integrator"]) == {"ros2"}


# -- on Dask ------------------------------------------------------------------------------


def test_a_two_worker_cluster_equals_the_serial_run(cluster, serial, tmp_path):
    _, client = cluster
    run = sweep(tiny(), tmp_path / "out", client=client)
    assert run.complete
    assert (run.computed, run.skipped, run.chunks) == (8, 0, 8)
    _same_rows(load_results(tmp_path / "out"), serial)
    html = run.summary.read_text()
    assert "Yield" in html
    assert "data:image/png;base64" in html
    # A rerun of a complete sweep computes nothing.
    again = sweep(tiny(), tmp_path / "out", client=client)
    assert (again.computed, again.skipped) == (0, 8)


def test_an_interrupted_sweep_resumes_where_it_stopped(cluster, serial, tmp_path):
    _, client = cluster
    out = tmp_path / "out"
    first = sweep(tiny(), out, client=client, max_chunks=3)
    assert (first.computed, first.remaining, first.summary) == (3, 5, None)
    kept = {p.name: p.stat().st_mtime_ns for p in (out / "chunks").glob("*.parquet")}
    assert len(kept) == 3
    second = sweep(tiny(), out, client=client)
    assert (second.computed, second.skipped, second.remaining) == (5, 3, 0)
    for name, mtime in kept.items():
        assert (out / "chunks" / name).stat().st_mtime_ns == mtime
    _same_rows(load_results(out), serial)
    # The folder belongs to this sweep: another one is refused before any work.
    with pytest.raises(OutputError, match="different sweep"):
        sweep(tiny(seed=9), out, client=client)


def test_a_sweep_stopped_by_ctrl_c_keeps_its_chunks_and_resumes(cluster, serial, tmp_path):
    """KeyboardInterrupt where Ctrl-C lands (between completed chunks): the call raises, what
    completed is on disk, nothing is left running, and a rerun computes only the rest."""
    _, client = cluster
    out = tmp_path / "out"
    seen = []

    def interrupt_after_two(done, total):
        seen.append(done)
        if len(seen) == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        sweep(tiny(), out, client=client, progress=interrupt_after_two)
    kept = sorted(p.name for p in (out / "chunks").glob("*.parquet"))
    assert len(kept) == 2
    assert not any(f.status == "pending" for f in client.futures.values())
    resumed = sweep(tiny(), out, client=client)
    assert (resumed.skipped, resumed.computed, resumed.remaining) == (2, 6, 0)
    _same_rows(load_results(out), serial)


def test_a_lost_worker_costs_no_chunk(cluster, serial, tmp_path):
    """A worker killed while the sweep runs: Dask replaces it and recomputes its chunks."""
    local, client = cluster
    spec = tiny(chunk=1)  # 24 one-plant chunks: some are in flight when the worker dies
    done = {}

    def run():
        done["run"] = sweep(spec, tmp_path / "out", client=client)

    thread = threading.Thread(target=run)
    thread.start()
    deadline = time.monotonic() + 60
    while not list((tmp_path / "out" / "chunks").glob("*.parquet")):
        assert time.monotonic() < deadline
        time.sleep(0.05)
    before = set(client.scheduler_info()["workers"])
    victim = sorted(local.workers)[0]
    local.workers[victim].process.process.kill()  # the worker process, not its nanny
    thread.join(timeout=120)
    assert not thread.is_alive()
    assert done["run"].complete
    _same_rows(load_results(tmp_path / "out"), serial)
    client.wait_for_workers(2, timeout=60)
    assert set(client.scheduler_info()["workers"]) != before


def test_a_failed_plant_is_a_row_with_its_error(cluster, tmp_path):
    """With a saturation limit, the paper's law sampled at 1 kHz (whose valves sit at their
    limits almost throughout, DESIGN.md §6) stops: every such run is a row with its error, the
    robust law's runs beside them stand, and the chunks are complete."""
    _, client = cluster
    spec = tiny(laws=("paper", "robust"), spreads=(0.05,), cycles=1.0, max_saturation=0.2)
    run = sweep(spec, tmp_path / "out", client=client)
    rows = load_results(tmp_path / "out")
    assert run.complete
    paper = rows["law"] == "paper"
    assert len(rows["plant"]) == 12
    assert not rows["ok"][paper].any()
    assert set(rows["error_kind"][paper]) == {"saturated"}
    assert all("saturat" in e for e in rows["error"][paper])
    assert np.isnan(rows["area_fraction"][paper]).all()
    assert not rows["meets_spec"][paper].any()
    assert rows["ok"][~paper].all()
    # The RK4 step of the paper's runs is each plant's own (not its chunk's stiffest).
    assert set(rows["integrator"][paper]) == {"rk4"}


def test_each_plant_gets_the_rk4_step_it_needs():
    from cilia.population.chunk import rk4_steps

    base = cilia.CiliumParams.default()
    assert rk4_steps(base, 1e-3) == 20  # 5e-5 s on the default cilium
    damped = base.scaled(damping=4.0)
    n = rk4_steps(damped, 1e-3)
    assert n > 20
    limit = cilia.Cilium(damped).stable_step([0.0, 0.0])["recommended"]
    assert 1e-3 / n <= limit


# -- the yield study ----------------------------------------------------------------------


def test_wilson_interval_matches_scipys_and_its_edges():
    from scipy.stats import binomtest

    # An independent implementation: SciPy's score interval for the binomial proportion.
    for k, n in ((8, 10), (0, 20), (20, 20), (3, 1000), (517, 1000)):
        ci = binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
        assert wilson_interval(k, n) == pytest.approx((ci.low, ci.high), rel=1e-12, abs=1e-15)
    assert wilson_interval(0, 20)[0] == 0.0
    assert wilson_interval(20, 20)[1] == 1.0
    assert math.isnan(wilson_interval(0, 0)[0])


def test_yields_and_sensitivities_follow_their_definitions(serial):
    points = yield_curves(serial)
    assert len(points) == 4  # 2 laws x 2 spreads
    for p in points:
        sel = (serial["law"] == p.law) & (serial["spread"] == p.spread)
        assert p.plants == sel.sum() == 6
        assert p.meeting == serial["meets_spec"][sel].sum()
        lo, hi = p.interval
        assert lo <= p.fraction <= hi
    by = {(p.law, p.spread): p for p in points}
    # The robust law holds every ±5% plant within the spec; a 30% spread costs yield.
    assert by[("robust", 0.05)].meeting == 6
    for law in ("open_loop", "robust"):
        assert by[(law, 0.3)].fraction <= by[(law, 0.05)].fraction
    sens = sensitivities(serial)
    assert {(s.parameter, s.segment) for s in sens if s.law == "robust"} == {
        (p, i) for p in ("stiffness", "area", "damping") for i in (1, 2)
    }
    at = serial["spread"] == 0.3
    for s in sens:
        sel = at & (serial["law"] == s.law)
        f = serial[f"{s.parameter}_{s.segment}"][sel]
        high = f > np.median(f)
        m = serial["meets_spec"][sel]
        assert s.effect == pytest.approx(m[high].mean() - m[~high].mean())


# -- the command --------------------------------------------------------------------------


def test_the_sweep_command_runs_in_portions_and_refuses_a_bad_spec(tmp_path):
    from typer.testing import CliRunner

    from cilia.cli import app

    spec = tmp_path / "s.toml"
    spec.write_text(
        'spreads = [0.1]\nplants = 4\nchunk = 2\nlaws = ["robust"]\ncycles = 1.0\n'
        '[parameters]\nstiffness = "normal"\n'
    )
    out = tmp_path / "out"
    runner = CliRunner()
    first = runner.invoke(
        app, ["sweep", str(spec), "-o", str(out), "--workers", "1", "--max-chunks", "1"]
    )
    assert first.exit_code == 3, first.output
    assert "rerun" in first.output
    second = runner.invoke(app, ["sweep", str(spec), "-o", str(out), "--workers", "1"])
    assert second.exit_code == 0, second.output
    assert "1 already there" in second.output
    assert (out / "summary.html").is_file()
    assert len(load_results(out)["plant"]) == 4
    spec.write_text("spreads = [-0.1]\n")
    bad = runner.invoke(app, ["sweep", str(spec), "-o", str(tmp_path / "o2")])
    assert bad.exit_code == 2
    assert "spreads must be finite and >= 0" in bad.output
    assert not (tmp_path / "o2").exists()
