"""Nothing lost (issue 11): every output-writing command leaves the user's files byte-identical,
refuses an output that is one of its inputs, writes atomically (no temporary file left after a
failure) with the usual file mode, and a report or run folder is replaced only as cilia wrote
it."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from cilia import _io
from cilia.cli import app
from cilia.report import Report

runner = CliRunner()


def _plant_user_files(folder: Path) -> dict[Path, bytes]:
    """Files a user keeps in a folder (as in the issue: data and a raw recording)."""
    files = {
        folder / "data.csv": b"t,q\n0,1\n",
        folder / "raw" / "experiment.mp4": os.urandom(2048),
        folder / "notes.txt": "sauvegarde \u00e9t\u00e9\n".encode(),
    }
    for path, content in files.items():
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(content)
    return files


def _intact(files: dict[Path, bytes]) -> None:
    for path, content in files.items():
        assert path.read_bytes() == content, f"{path} changed"


def _no_temporaries(folder: Path) -> None:
    left = [p.name for p in folder.rglob("*") if ".tmp" in p.name or "staging" in p.name]
    assert not left, left


def _invoke(args: list[str], code: int = 0):
    r = runner.invoke(app, args)
    assert r.exit_code == code, r.output
    return r


# --- folder outputs: simulate, track, reproduce ------------------------------------------------

SIMULATE = ["simulate", "--period", "1", "--cycles", "1"]
TRACK = ["track", "--frequency", "2", "--cycles", "1"]


@pytest.mark.parametrize("command", [SIMULATE, TRACK], ids=["simulate", "track"])
def test_a_run_folder_is_never_taken_from_the_user(tmp_path, command):
    # A folder with the user's files and no manifest: refused before any work, one line.
    mine = _plant_user_files(tmp_path / "mine")
    r = _invoke([*command, "-o", str(tmp_path / "mine")], code=2)
    assert "not empty" in r.output
    _intact(mine)
    # A regular file as the folder: refused, the file untouched.
    target = tmp_path / "file.bin"
    target.write_bytes(b"precious")
    _invoke([*command, "-o", str(target)], code=2)
    assert target.read_bytes() == b"precious"
    # A new folder: written with a manifest; files the user adds later survive a re-run.
    out = tmp_path / "run"
    _invoke([*command, "-o", str(out)])
    manifest = json.loads((out / _io.MANIFEST).read_text())
    assert set(manifest["files"]) == {"run.csv", "run.png", "metrics.json"}
    added = _plant_user_files(out)
    _invoke([*command, "-o", str(out), "--format", "npz"])
    _intact(added)
    assert not (out / "run.csv").exists(), "the earlier run's record is replaced as a whole"
    assert (out / "run.npz").exists()
    assert set(json.loads((out / _io.MANIFEST).read_text())["files"]) == {
        "run.npz",
        "run.png",
        "metrics.json",
    }
    _no_temporaries(out)


def test_the_current_folder_is_not_emptied(tmp_path, monkeypatch):
    mine = _plant_user_files(tmp_path)
    monkeypatch.chdir(tmp_path)
    _invoke([*SIMULATE, "-o", "."], code=2)
    _invoke(["reproduce", "--quick", "-o", "."], code=2)
    _intact(mine)


def test_an_input_inside_the_output_folder_is_refused(tmp_path, params):
    out = tmp_path / "run"
    _invoke([*SIMULATE, "-o", str(out)])
    config = out / "plant.toml"
    params.save(config)
    before = config.read_bytes()
    r = _invoke([*SIMULATE, "-o", str(out), "--config", str(config)], code=2)
    assert "--config" in r.output
    assert config.read_bytes() == before


def test_reproduce_refuses_before_the_study(tmp_path):
    mine = _plant_user_files(tmp_path / "report")
    start = time.perf_counter()
    r = _invoke(["reproduce", "--quick", "-o", str(tmp_path / "report")], code=2)
    assert "cilia never replaces files it did not create" in r.output
    assert time.perf_counter() - start < 30, "refused only after running the study"
    _intact(mine)
    target = tmp_path / "report.html"
    target.write_bytes(b"<html>mine</html>")
    _invoke(["reproduce", "--quick", "-o", str(target)], code=2)
    assert target.read_bytes() == b"<html>mine</html>"
    assert not list(tmp_path.glob(".report*")), "nothing moved aside"


def test_a_report_replaces_only_what_it_wrote(tmp_path):
    out = tmp_path / "report"
    first = Report("first")
    first.attach("figures/a.png", b"A")
    first.attach("tables/old.csv", b"old")
    first.write(out)
    mode = (out / "index.html").stat().st_mode & 0o777
    umask = os.umask(0)
    os.umask(umask)
    assert mode == 0o666 & ~umask
    assert (out.stat().st_mode & 0o777) == 0o777 & ~umask, "folder mode follows the umask"
    added = {out / "figures" / "mine.png": b"user figure", out / "README": b"keep me"}
    for p, content in added.items():
        p.write_bytes(content)
    second = Report("second")
    second.attach("figures/a.png", b"A2")
    second.write(out)
    _intact(added)
    assert (out / "figures" / "a.png").read_bytes() == b"A2"
    assert not (out / "tables").exists(), "the earlier report's own files (and folder) go"
    assert "second" in (out / "index.html").read_text()
    # A file the new report would write but that cilia did not write is refused.
    (out / "tables").mkdir()
    (out / "tables" / "new.csv").write_bytes(b"user's")
    third = Report("third")
    third.attach("tables/new.csv", b"cilia's")
    with pytest.raises(_io.OutputError, match="not written by cilia"):
        third.write(out)
    assert (out / "tables" / "new.csv").read_bytes() == b"user's"
    _no_temporaries(out)


def test_a_damaged_or_hostile_manifest_deletes_nothing(tmp_path):
    out = tmp_path / "report"
    out.mkdir()
    victim = tmp_path / "victim.txt"
    victim.write_bytes(b"outside")
    (out / _io.MANIFEST).write_text(json.dumps({"written_by": "cilia", "files": ["../victim.txt"]}))
    with pytest.raises(_io.OutputError, match="damaged"):
        Report("x").write(out)
    (out / _io.MANIFEST).write_text("{not json")
    with pytest.raises(_io.OutputError, match="damaged"):
        Report("x").write(out)
    assert victim.read_bytes() == b"outside"


# --- file outputs: extract, fold, identify, render ---------------------------------------------


@pytest.fixture(scope="module")
def video(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("video")
    path = folder / "v.avi"
    _invoke(
        ["render", str(path), "--cycles", "3", "--period", "2", "--fps", "25", "--size", "160x120",
         "--scale", "9000", "--noise", "0", "--audio", "none", "--truth", str(folder / "t.csv")]
    )  # fmt: skip
    return path


@pytest.fixture(scope="module")
def curvatures(video, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("curv") / "c.csv"
    _invoke(["extract", str(video), "-o", str(out), "--no-progress"])
    return out


def test_extract_never_overwrites_its_video(video, tmp_path):
    copy = tmp_path / "v.avi"
    copy.write_bytes(video.read_bytes())
    mine = _plant_user_files(tmp_path)
    r = _invoke(["extract", str(copy), "-o", str(copy), "--no-progress"], code=2)
    assert "is the input VIDEO" in r.output
    assert copy.read_bytes() == video.read_bytes()
    _invoke(["extract", str(copy), "-o", str(tmp_path / "raw"), "--no-progress"], code=2)
    _invoke(["extract", str(copy), "-o", str(tmp_path / "out.csv"), "--no-progress"])
    _intact(mine)
    _no_temporaries(tmp_path)


def test_fold_is_atomic_and_spares_its_input(curvatures, tmp_path):
    data = tmp_path / "c.csv"
    data.write_bytes(curvatures.read_bytes())
    mine = _plant_user_files(tmp_path)
    _invoke(["fold", str(data), "-o", str(data), "--period", "2"], code=2)
    _invoke(["fold", str(data), "-o", str(tmp_path / "f.png"), "--figure", str(tmp_path / "f.png"),
             "--period", "2"], code=2)  # fmt: skip
    assert data.read_bytes() == curvatures.read_bytes()
    # A failing fold (order too high for the data) leaves no partial output.
    out = tmp_path / "cycle.csv"
    out.write_bytes(b"previous cycle")
    _invoke(["fold", str(data), "-o", str(out), "--period", "2", "--order", "100"], code=2)
    assert out.read_bytes() == b"previous cycle"
    _invoke(["fold", str(data), "-o", str(out), "--period", "2", "--order", "3"])
    assert out.read_text().startswith("phase,")
    _intact(mine)
    _no_temporaries(tmp_path)


def test_identify_spares_its_inputs(curvatures, tmp_path, params):
    data = tmp_path / "c.csv"
    data.write_bytes(curvatures.read_bytes())
    config = tmp_path / "prior.toml"
    params.save(config)
    prior = config.read_bytes()
    mine = _plant_user_files(tmp_path)
    for target, name in ((data, "CURVATURES"), (config, "--config")):
        r = _invoke(["identify", str(data), "--trapezoid", "2,0.1,0.4,0.1", "--config",
                     str(config), "-o", str(target)], code=2)  # fmt: skip
        assert name in r.output
    assert data.read_bytes() == curvatures.read_bytes()
    assert config.read_bytes() == prior
    _intact(mine)


def test_render_spares_its_inputs_and_leaves_no_temporaries(curvatures, tmp_path):
    data = tmp_path / "c.csv"
    data.write_bytes(curvatures.read_bytes())
    mine = _plant_user_files(tmp_path)
    out = tmp_path / "again.avi"
    for args in (
        [str(data.with_suffix(".avi")), "--csv", str(data), "--truth", str(data)],
        [str(out), "--truth", str(out)],
        [
            str(tmp_path / "raw") + ".avi",
            "--audio",
            "wav",
            "--truth",
            str(tmp_path / "raw.avi.wav"),
        ],
    ):
        _invoke(["render", *args, "--size", "64x48"], code=2)
    assert data.read_bytes() == curvatures.read_bytes()
    _invoke(["render", str(out), "--csv", str(data), "--size", "160x120", "--scale", "9000",
             "--truth", str(tmp_path / "truth.csv")])  # fmt: skip
    assert out.stat().st_size > 0
    assert (tmp_path / "truth.csv").stat().st_size > 0
    _intact(mine)
    _no_temporaries(tmp_path)


def test_atomic_open_cleans_up_and_respects_the_umask(tmp_path):
    target = tmp_path / "x.csv"
    target.write_bytes(b"old")

    def interrupted_write():
        with _io.atomic_open(target, "w") as f:
            f.write("half")
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        interrupted_write()
    assert target.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["x.csv"]
    old = os.umask(0o027)
    try:
        _io.atomic_write_bytes(tmp_path / "y.csv", b"new")
    finally:
        os.umask(old)
    assert (tmp_path / "y.csv").stat().st_mode & 0o777 == 0o640
    with pytest.raises(_io.OutputError, match="folder"):
        _io.atomic_write_bytes(tmp_path, b"x")


# --- SIGTERM runs the clean-up --------------------------------------------------------------------


def test_sigterm_during_reproduce_leaves_no_temporary_files(tmp_path):
    scratch = tmp_path / "tmp"
    scratch.mkdir()
    out = tmp_path / "report"
    env = {**os.environ, "TMPDIR": str(scratch)}
    code = "from cilia.cli import main; main()"
    proc = subprocess.Popen(
        [sys.executable, "-c", code, "reproduce", "--quick", "-o", str(out)],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    # Wait until the study has made its temporary folder (the film stage), then stop it.
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not any(scratch.iterdir()):
        time.sleep(0.05)
    assert any(scratch.iterdir()), "the study never started"
    time.sleep(1.0)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + signal.SIGTERM, err.decode()
    assert list(scratch.iterdir()) == []
    assert not out.exists()
    assert not [p for p in tmp_path.iterdir() if p.name not in ("tmp",)]


def test_binary_and_malformed_csv_are_one_line_errors(tmp_path):
    binary = tmp_path / "b.csv"
    binary.write_bytes(bytes(range(256)) * 8)
    huge = tmp_path / "h.csv"
    huge.write_text('q1_per_m,q2_per_m\n"' + "x" * 200_000 + '",1\n')
    for path in (binary, huge):
        for args in (["fold", str(path)], ["render", str(tmp_path / "o.avi"), "--csv", str(path)],
                     ["identify", str(path), "--trapezoid", "8,0.1,0.4,0.1"]):  # fmt: skip
            r = _invoke(args, code=2)
            assert "Traceback" not in r.output
            assert r.exception is None or isinstance(r.exception, SystemExit)
    nan = tmp_path / "nan.csv"
    np.savetxt(nan, np.full((5, 2), np.nan), delimiter=",", header="q1_per_m,q2_per_m", comments="")
    r = _invoke(["render", str(tmp_path / "nan.avi"), "--csv", str(nan)], code=2)
    assert "no row" in r.output
    assert not (tmp_path / "nan.avi").exists()
