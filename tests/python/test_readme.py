"""The README's quickstart runs and says what it prints."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[2] / "README.md"


def test_quickstart_runs_and_its_comments_are_true(capsys):
    code = re.search(r"```python\n(.*?)```", README.read_text("utf-8"), re.S).group(1)
    namespace: dict = {}
    exec(compile(code, "README quickstart", "exec"), namespace)
    run, open_loop, loop = namespace["run"], namespace["open_loop"], namespace["loop"]
    assert run.metrics.area_ratio == pytest.approx(1.0, abs=1e-3)
    assert run.metrics.tracking_rms < 1e-6
    assert open_loop.metrics.swept_area / loop.area == pytest.approx(0.16, abs=0.01)


def test_rod_example_runs_and_its_comment_is_true():
    # The README's second example: identify a model on the Cosserat rod, design the loop inside
    # its reach, close the loop through a 100-fps camera (about 30 s).
    import os

    if os.environ.get("CILIA_REQUIRE_EXTRAS") != "1":
        pytest.importorskip("elastica")
    code = re.findall(r"```python\n(.*?)```", README.read_text("utf-8"), re.S)[1]
    namespace: dict = {}
    exec(compile(code, "README rod example", "exec"), namespace)
    run = namespace["run"]
    assert run.metrics.area_ratio == pytest.approx(1.04, abs=0.03)
    assert run.metrics.tracking_rms < 5e-5
    assert max(run.metrics.saturation_fraction) < 0.1


def test_sweep_example_runs_and_its_comments_are_true(tmp_path, monkeypatch):
    # The README's third example: a small yield sweep on a local Dask cluster (about 15 s).
    import os

    if os.environ.get("CILIA_REQUIRE_EXTRAS") != "1":
        pytest.importorskip("distributed")
    code = re.findall(r"```python\n(.*?)```", README.read_text("utf-8"), re.S)[2]
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    exec(compile(code, "README sweep example", "exec"), namespace)
    run, rows = namespace["run"], namespace["rows"]
    assert run.complete
    assert len(rows["plant"]) == 300
    assert run.summary == Path("yield") / "summary.html"
    assert (tmp_path / "yield" / "summary.html").stat().st_size > 10_000


def test_video_example_runs_and_its_comment_is_true(tmp_path, monkeypatch):
    # The README's fourth example: a rendered rig (tilted camera, a substrate), calibrated from
    # a chessboard and a rest frame, extracted and tracked (about 10 s).
    import numpy as np

    code = re.findall(r"```python\n(.*?)```", README.read_text("utf-8"), re.S)[3]
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    exec(compile(code, "README video example", "exec"), namespace)
    result, q = namespace["result"], namespace["q"]
    assert result.summary.measured == 100
    error = np.sqrt(np.mean((result.q - q) ** 2, axis=0)) / np.ptp(q, axis=0)
    assert np.all(error < 0.005)
    assert (tmp_path / "q.csv").is_file()
