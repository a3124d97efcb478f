"""Extraction on several processes (cilia.vision.parallel) gives the serial run's rows, row for
row, on a whole file, a truncated one and a damaged one."""

from __future__ import annotations

import numpy as np
import pytest

import cilia
from cilia import render, video

FPS = 25.0


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    scene = render.Scene(size=(320, 240), scale=18e3)
    q = render.realistic_trajectory(np.arange(240) / FPS, cilia.Trapezoid(delay=0.37))
    path = tmp_path_factory.mktemp("parallel") / "v.avi"
    return render.render_video(path, q, fps=FPS, scene=scene, seed=3)


def rows(result):
    return np.column_stack([result.frame, result.time, result.q, result.flags])


def test_parallel_rows_are_the_serial_rows(rendered, tmp_path):
    serial = video.extract(rendered.path, tmp_path / "serial.csv", rendered.calibration, workers=1)
    parallel = video.extract(
        rendered.path, tmp_path / "parallel.csv", rendered.calibration, workers=2
    )
    assert serial.summary.frames == parallel.summary.frames == 240
    np.testing.assert_array_equal(rows(serial), rows(parallel))
    assert (tmp_path / "serial.csv").read_text() == (tmp_path / "parallel.csv").read_text()


def test_parallel_run_of_a_truncated_file_says_so(rendered, tmp_path):
    data = rendered.path.read_bytes()
    cut = tmp_path / "cut.avi"
    cut.write_bytes(data[: len(data) // 2])
    serial = video.extract(cut, None, rendered.calibration, workers=1)
    parallel = video.extract(cut, None, rendered.calibration, workers=2)
    assert parallel.summary.fault is not None
    assert ("truncated" in parallel.summary.fault) == ("truncated" in serial.summary.fault)
    np.testing.assert_array_equal(rows(serial), rows(parallel))


def test_parallel_run_of_a_damaged_file_is_the_serial_run(rendered, tmp_path):
    # 20 kB of noise over the middle of an MJPEG AVI: three frames lost. The AVI's index numbers
    # every frame after the damage (FFmpeg's demuxer would renumber them), so the serial and
    # the parallel run have the same rows, one per frame, the lost frames flagged.
    data = bytearray(rendered.path.read_bytes())
    middle = len(data) // 2
    noise = np.random.default_rng(0).integers(0, 256, 20_000, dtype=np.uint8)
    data[middle : middle + noise.size] = noise.tobytes()
    broken = tmp_path / "broken.avi"
    broken.write_bytes(bytes(data))
    serial = video.extract(broken, None, rendered.calibration, workers=1)
    parallel = video.extract(broken, None, rendered.calibration, workers=2)
    np.testing.assert_array_equal(rows(serial), rows(parallel))
    assert serial.frame.tolist() == list(range(len(rendered.q)))
    assert serial.summary.fault is None
    assert parallel.summary.fault is None
    assert 1 <= (~serial.ok).sum() <= 5
    good = serial.ok
    error = np.abs(serial.q[good] - rendered.q[serial.frame[good]])
    assert np.all(error <= 0.03 * np.ptp(rendered.q, axis=0))


def test_workers_must_be_a_positive_integer(rendered):
    with pytest.raises(ValueError, match="workers"):
        video.extract(rendered.path, None, rendered.calibration, workers=0)


def test_extract_command_says_a_run_was_partial(rendered, tmp_path):
    from typer.testing import CliRunner

    from cilia import cli_video

    data = rendered.path.read_bytes()
    cut = tmp_path / "cut.avi"
    cut.write_bytes(data[: len(data) // 2])
    output = tmp_path / "cut.csv"
    calibration = rendered.calibration
    arguments = [
        "extract",
        str(cut),
        "-o",
        str(output),
        "--no-progress",
        "--scale",
        str(calibration.scale),
        "--base",
        f"{calibration.base[0]},{calibration.base[1]}",
        "--direction",
        str(calibration.direction),
    ]
    result = CliRunner().invoke(cli_video.app, arguments)
    assert result.exit_code == 3, result.output
    assert "partial" in result.output
    assert output.is_file()
    assert "DECODE_ERROR" in output.read_text().splitlines()[-1]
    bad = CliRunner().invoke(cli_video.app, [*arguments[:5], "--workers", "0"])
    assert bad.exit_code == 2
    assert "--workers" in bad.output
