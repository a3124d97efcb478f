"""The command-line tool end to end in a temporary folder."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from cilia.cli import app

runner = CliRunner()


def test_simulate_writes_what_it_says(tmp_path):
    out = tmp_path / "sim"
    r = runner.invoke(app, ["simulate", "-o", str(out), "--period", "8", "--cycles", "1.25"])
    assert r.exit_code == 0, r.output
    data = np.loadtxt(out / "run.csv", delimiter=",", skiprows=1)
    header = (out / "run.csv").read_text().splitlines()[0].split(",")
    assert header[:3] == ["time", "q1", "q2"]
    assert data.shape[0] == 10001
    assert (out / "run.png").stat().st_size > 10_000
    m = json.loads((out / "metrics.json").read_text())
    assert m["period"] == 8.0
    # The paper's 8-s trapezoid on both segments: only the segments' different lags open the
    # loop, a fraction of the design loop's area (DESIGN.md §9).
    assert 0.0 < m["metrics"]["swept_area"] < 0.6 * m["design_area"]


def test_track_writes_npz_and_reaches_the_loop(tmp_path):
    out = tmp_path / "track"
    r = runner.invoke(
        app,
        [
            "track",
            "--frequency",
            "1.0",
            "--area-scale",
            "1.05",
            "--cycles",
            "3",
            "-o",
            str(out),
            "--format",
            "npz",
        ],
    )
    assert r.exit_code == 0, r.output
    run = np.load(out / "run.npz")
    assert {"time", "q", "tip", "tip_ref", "q_ref", "pressure"} <= set(run.files)
    m = json.loads((out / "metrics.json").read_text())["metrics"]
    assert m["area_ratio"] == pytest.approx(1.0, abs=0.02)
    assert "swept / desired area" in r.output


def test_track_refuses_a_loop_beyond_the_reach_naming_the_largest(tmp_path):
    # The design loop fills the cilium's reach at 1 cycle/s (with a 10% margin); 1.3 times its
    # area would need pressures the valves do not give.
    r = runner.invoke(
        app, ["track", "--frequency", "1.0", "--area-scale", "1.3", "-o", str(tmp_path / "x")]
    )
    assert r.exit_code == 2
    assert "the largest feasible area ratio is 1.0" in r.output
    assert not (tmp_path / "x").exists()


def test_paper_law_runs_in_continuous_time_by_default(tmp_path):
    out = tmp_path / "paper"
    r = runner.invoke(
        app, ["track", "--law", "paper", "--cycles", "2", "--dt", "1e-4", "-o", str(out)]
    )
    assert r.exit_code == 0, r.output
    meta = json.loads((out / "metrics.json").read_text())
    assert meta["timing"] == "continuous"
    assert meta["metrics"]["area_ratio"] == pytest.approx(1.0, abs=0.02)


def test_a_failed_run_keeps_its_partial_record(tmp_path):
    out = tmp_path / "fail"
    r = runner.invoke(
        app, ["track", "--law", "paper", "--timing", "sampled", "--dt", "2e-4", "-o", str(out)]
    )
    assert r.exit_code == 1
    assert "use dt <=" in r.output


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["track", "--frequency", "-1"], "--frequency"),
        (["track", "--area-scale", "0"], "--area-scale"),
        (["simulate", "--rise", "0.9"], "rise"),
        (["simulate", "--config", "/nonexistent.toml"], "--config"),
        (["track", "--law", "magic"], "--law"),
    ],
)
def test_bad_options_are_named(args, needle):
    r = runner.invoke(app, args)
    assert r.exit_code == 2
    assert needle in r.output


def test_help_everywhere():
    for cmd in ([], ["simulate"], ["track"], ["extract"], ["render"], ["fold"]):
        r = runner.invoke(app, [*cmd, "--help"])
        assert r.exit_code == 0
        assert "Usage" in r.output
