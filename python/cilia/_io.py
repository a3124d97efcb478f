"""Safe file output: nothing cilia did not create is ever deleted or replaced.

* :func:`atomic_open` writes to a temporary file beside the target and renames it into place,
  so an interrupted run never leaves a half-written file under the final name, and removes the
  temporary file on every exit Python sees (exceptions, Ctrl-C, SIGTERM once
  :func:`raise_on_sigterm` is installed, as the ``cilia`` command does). The file gets the
  usual mode (``0o666`` less the umask), not the temporary file's ``0o600``.
* :func:`write_folder` writes an output *folder* (a report, a run's record): the folder carries
  a manifest (:data:`MANIFEST`) listing the files cilia wrote. A missing or empty folder is
  created or filled; an earlier cilia output (one with a manifest) is replaced as a whole, and
  only the files its manifest lists are removed or replaced; anything else in it is left alone.
  A non-empty folder without a manifest, a regular file, or a folder whose manifest does not
  cover a file about to be written is refused with :class:`OutputError`.
* :func:`check_outputs` refuses an output that is (or would overwrite, or would contain) one of
  the command's inputs, or two outputs that are the same file.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import tempfile
import threading
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path, PurePosixPath
from typing import IO

MANIFEST = ".cilia-manifest.json"
"""Name of the marker file of a folder written by cilia."""

_STAGING_PREFIX = ".cilia-staging-"
_umask_lock = threading.Lock()


class OutputError(ValueError):
    """An output path that cilia refuses to write (the message says why, on one line)."""


def _file_mode() -> int:
    """``0o666`` less the process umask (what ``open(path, 'w')`` would give a new file)."""
    with _umask_lock:
        mask = os.umask(0)
        os.umask(mask)
    return 0o666 & ~mask


def _refuse_directory(target: Path) -> None:
    if target.is_dir():
        raise OutputError(f"{str(target)!r} is a folder; give a file name to write")


@contextlib.contextmanager
def atomic_open(path: str | Path, mode: str = "w", **kwargs) -> Iterator[IO]:
    """Opens a temporary file next to ``path``; on success it replaces ``path``.

    Raises :class:`OutputError` if ``path`` is a folder (it is never replaced by a file).
    """
    target = Path(path)
    _refuse_directory(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    os.close(fd)
    try:
        os.chmod(tmp, _file_mode())
        with open(tmp, mode, **kwargs) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Writes ``data`` to ``path`` atomically."""
    with atomic_open(path, "wb") as f:
        f.write(data)


@contextlib.contextmanager
def temporary_path(path: str | Path, suffix: str | None = None) -> Iterator[Path]:
    """A new empty temporary file beside ``path`` (same folder, hidden name, ``suffix`` or
    ``path``'s), removed on every exit Python sees unless it was renamed away meanwhile."""
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(
        prefix=f".{target.stem}.", suffix=f".tmp{suffix or target.suffix}", dir=target.parent
    )
    os.close(fd)
    try:
        os.chmod(tmp, _file_mode())
        yield Path(tmp)
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)


@contextlib.contextmanager
def atomic_path(path: str | Path, suffix: str | None = None) -> Iterator[Path]:
    """A temporary path beside ``path`` for a writer that needs a file name (a video encoder);
    on success it is renamed to ``path``, on any exit Python sees it is removed.

    ``suffix`` (default: ``path``'s) lets the writer pick its format from the name.
    """
    target = Path(path)
    _refuse_directory(target)
    with temporary_path(target, suffix) as tmp:
        yield tmp
        os.replace(tmp, target)


# --- output folders --------------------------------------------------------------------------


def _relative(name: str) -> str:
    """A manifest entry: a relative POSIX path inside the folder, with no ``..``."""
    p = PurePosixPath(name)
    if p.is_absolute() or not p.parts or any(part in ("..", "") for part in p.parts):
        raise OutputError(f"output file name {name!r} is not a plain relative path")
    return p.as_posix()


def _read_manifest(folder: Path) -> set[str] | None:
    """The files an earlier cilia output in ``folder`` wrote, or ``None`` if it has no manifest."""
    marker = folder / MANIFEST
    if not marker.exists():
        return None
    try:
        data = json.loads(marker.read_text("utf-8"))
        files = data["files"]
        if data.get("written_by") != "cilia" or not isinstance(files, list):
            raise TypeError
        return {_relative(str(f)) for f in files}
    except (OSError, ValueError, TypeError, KeyError):
        raise OutputError(
            f"{str(folder)!r} has a damaged {MANIFEST}; remove the folder or choose another"
        ) from None


def _user_entries(folder: Path) -> list[str]:
    # Staging folders of an interrupted cilia run are not the user's.
    return sorted(e.name for e in folder.iterdir() if not e.name.startswith(_STAGING_PREFIX))


def check_output_folder(folder: str | Path) -> set[str]:
    """Whether cilia may write an output folder here; returns the files an earlier cilia output
    there wrote (empty for a new or empty folder).

    Raises
    ------
    OutputError
        ``folder`` is a file, or a non-empty folder that is not a cilia output.
    """
    target = Path(folder)
    if not target.exists():
        if target.is_symlink():
            raise OutputError(f"{str(target)!r} is a broken link; choose another output folder")
        return set()
    if not target.is_dir():
        raise OutputError(
            f"{str(target)!r} is a file, not a folder; give a new or empty folder for the output"
        )
    previous = _read_manifest(target)
    if previous is not None:
        return previous
    entries = _user_entries(target)
    if entries:
        shown = ", ".join(entries[:3]) + (", ..." if len(entries) > 3 else "")
        raise OutputError(
            f"{str(target)!r} is not empty ({shown}) and is not a folder cilia wrote (no "
            f"{MANIFEST}); choose a new or empty folder: cilia never replaces files it did not "
            "create"
        )
    return set()


def _write_manifest(folder: Path, kind: str, files: Iterable[str]) -> None:
    text = json.dumps({"written_by": "cilia", "kind": kind, "files": sorted(files)}, indent=1)
    atomic_write_bytes(folder / MANIFEST, (text + "\n").encode("utf-8"))


def _remove_empty_parents(path: Path, root: Path) -> None:
    parent = path.parent
    while parent != root and root in parent.parents:
        try:
            parent.rmdir()  # only if empty
        except OSError:
            return
        parent = parent.parent


def write_folder(folder: str | Path, files: Mapping[str, bytes], kind: str) -> Path:
    """Writes ``files`` (relative name -> content) into the output folder ``folder``.

    Each file is staged in a hidden folder inside ``folder`` and then renamed into place, so a
    reader sees either the old or the new version of every file; the manifest is written first
    with the old and new files (an interruption leaves nothing unaccounted for) and last with
    the new ones. Files of the earlier cilia output that this one does not write are removed;
    nothing else is touched. Returns the folder.

    Raises
    ------
    OutputError
        See :func:`check_output_folder`; also when a file to write exists in the folder but
        was not written by cilia, or a name is not a plain relative path.
    """
    target = Path(folder)
    names = {_relative(n): data for n, data in files.items()}
    if MANIFEST in names:
        raise OutputError(f"{MANIFEST} is cilia's own marker file")
    previous = check_output_folder(target)
    for name in names:
        existing = target / name
        if (existing.exists() or existing.is_symlink()) and name not in previous:
            raise OutputError(
                f"{str(existing)!r} exists and was not written by cilia; move it or choose "
                "another output folder"
            )
        for parent in PurePosixPath(name).parents:
            sub = target / parent
            if str(parent) != "." and (sub.is_symlink() or (sub.exists() and not sub.is_dir())):
                raise OutputError(f"{str(sub)!r} is not a plain folder; cannot write {name}")
    target.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=_STAGING_PREFIX, dir=target))
    try:
        mode = _file_mode()
        for name, data in names.items():
            p = staging / name
            p.parent.mkdir(parents=True, exist_ok=True)
            p.write_bytes(data)
            os.chmod(p, mode)
        _write_manifest(target, kind, previous | set(names))
        for name in names:
            dest = target / name
            dest.parent.mkdir(parents=True, exist_ok=True)
            os.replace(staging / name, dest)
        for name in sorted(previous - set(names)):
            old = target / name
            if old.is_file() or old.is_symlink():
                old.unlink()
                _remove_empty_parents(old, target)
        _write_manifest(target, kind, names)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return target


# --- inputs vs outputs -----------------------------------------------------------------------


def _same(a: Path, b: Path) -> bool:
    if a.exists() and b.exists():
        with contextlib.suppress(OSError):
            return os.path.samefile(a, b)
    return a.resolve() == b.resolve()


def _inside(path: Path, folder: Path) -> bool:
    p, f = path.resolve(), folder.resolve()
    return f in p.parents


def check_outputs(
    outputs: Mapping[str, str | Path | None],
    inputs: Mapping[str, str | Path | None],
    folders: Iterable[str] = (),
) -> None:
    """Refuses outputs that would destroy an input or each other.

    ``outputs`` and ``inputs`` map an argument's name (as the user typed it, e.g. ``'--output'``)
    to its path (``None`` entries are skipped); ``folders`` names the outputs that are folders,
    which may not contain an input either.

    Raises
    ------
    OutputError
        Naming both arguments.
    """
    outs = [(n, Path(p)) for n, p in outputs.items() if p is not None]
    ins = [(n, Path(p)) for n, p in inputs.items() if p is not None]
    folder_names = set(folders)
    for name, out in outs:
        for in_name, inp in ins:
            if _same(out, inp):
                raise OutputError(
                    f"{name} {str(out)!r} is the input {in_name}: choose another output path"
                )
            if name in folder_names and _inside(inp, out):
                raise OutputError(
                    f"{name} {str(out)!r} holds the input {in_name} {str(inp)!r}: choose "
                    "another output folder"
                )
    for i, (name, out) in enumerate(outs):
        for other, path in outs[i + 1 :]:
            if _same(out, path):
                raise OutputError(f"{name} and {other} are the same file {str(out)!r}")


# --- signals ---------------------------------------------------------------------------------


def _sigterm(signum, frame):  # pragma: no cover - exercised through a subprocess
    raise SystemExit(128 + signum)


def raise_on_sigterm() -> None:
    """Turns SIGTERM into ``SystemExit(143)`` in the main thread, so that ``finally`` blocks and
    context managers (temporary files, staging folders) run as they do for Ctrl-C. Called by
    the ``cilia`` command; a program embedding cilia may call it too."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _sigterm)


# --- text input ------------------------------------------------------------------------------


def read_csv_rows(path: str | Path, max_bytes: int = 2**31) -> list[list[str]]:
    """The non-empty rows of a CSV text file.

    Raises
    ------
    ValueError
        The file is missing, a folder, larger than ``max_bytes``, not text (binary), or not
        valid CSV; the message names the file.
    """
    import csv

    p = Path(path)
    if not p.is_file():
        raise ValueError(f"{str(p)!r} is not a file")
    if p.stat().st_size > max_bytes:
        raise ValueError(f"{str(p)!r} is larger than {max_bytes} bytes; is it a CSV?")
    try:
        with open(p, newline="", encoding="utf-8") as handle:
            return [r for r in csv.reader(handle) if r]
    except UnicodeDecodeError:
        raise ValueError(f"{str(p)!r} is not a UTF-8 text CSV (binary data?)") from None
    except csv.Error as e:
        raise ValueError(f"{str(p)!r} is not a valid CSV: {e}") from None
