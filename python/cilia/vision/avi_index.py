"""Frame numbers of an AVI file's video chunks from its own index (``idx1``).

FFmpeg's AVI demuxer numbers the packets it reads one after another. When a stretch of the
file is damaged it resynchronises on the next chunk header it recognises and goes on counting
from where it was, so every later frame gets the number (and time stamp) of a frame it is not:
on a Motion-JPEG recording with 20 kB of noise in the middle, 3 frames vanish and the next 40
rows are measured on the right images under the wrong frame numbers. An AVI file carries an
index of its chunks in file order, so the k-th video chunk of the index is frame k; the byte
position FFmpeg reports for each packet then says which frame it is, whatever was lost before
it. Used by :class:`cilia.vision.reader.VideoFrames` for intra-only codecs (Motion-JPEG,
FFV1, raw video: one packet, one frame).

Only the AVI 1.0 index of the first ``RIFF`` list is read: a file longer than about 1 GB
(OpenDML, several ``RIFF`` lists) or an index that does not match the chunks it points to gives
``None``, and the reader keeps FFmpeg's numbering.
"""

from __future__ import annotations

import itertools
import struct
from pathlib import Path

__all__ = ["avi_frame_positions"]

_HEADER = struct.Struct("<4sI")
_ENTRY = struct.Struct("<4sIII")


def avi_frame_positions(path: str | Path, stream: int = 0) -> dict[int, int] | None:
    """Frame number of each video chunk of an AVI file, by the byte position of its data.

    Parameters
    ----------
    path : str or Path
        The AVI file.
    stream : int, optional
        The video stream's number in the file (its chunks are ``'00dc'``/``'00db'`` for 0).
        Default 0.

    Returns
    -------
    dict of int to int or None
        ``{position: frame}`` with the position of each chunk's data in bytes from the start of
        the file (what FFmpeg reports as a packet's ``pos``), ``None`` if the file is not an
        AVI 1.0 file with an index that matches its chunks.
    """
    path = Path(path)
    try:
        size = path.stat().st_size
        with path.open("rb") as f:
            head = f.read(12)
            if len(head) < 12 or head[:4] != b"RIFF" or head[8:12] != b"AVI ":
                return None
            riff_end = min(size, 8 + struct.unpack_from("<I", head, 4)[0])
            movi, index = _find_movi_and_index(f, riff_end)
            if movi is None or index is None:
                return None
            return _positions(f, movi, index, stream, size)
    except OSError:
        return None


def _find_movi_and_index(f, end: int) -> tuple[int | None, bytes | None]:
    """The position of the ``movi`` list's type field and the ``idx1`` chunk's data."""
    movi = index = None
    pos = 12
    while pos + 8 <= end:
        f.seek(pos)
        raw = f.read(8)
        if len(raw) < 8:
            break
        fourcc, length = _HEADER.unpack(raw)
        if fourcc == b"LIST" and f.read(4) == b"movi":
            movi = pos + 8
        elif fourcc == b"idx1":
            index = f.read(length)
        pos += 8 + length + (length & 1)
    return movi, index


def _well_formed(fourcc: bytes) -> bool:
    """A chunk id an index may list: a stream's two digits and a type (``00dc``, ``01wb``,
    ...), or a ``rec `` list."""
    return fourcc == b"rec " or (fourcc[:2].isdigit() and fourcc[2:].isalpha())


def _positions(f, movi: int, index: bytes, stream: int, size: int) -> dict[int, int] | None:
    ids = (f"{stream:02d}dc".encode(), f"{stream:02d}db".encode())
    entries = list(_ENTRY.iter_unpack(index[: len(index) // 16 * 16]))
    # A damaged index is not used at all: one entry dropped would renumber every later frame.
    if not all(_well_formed(fourcc) for fourcc, *_ in entries):
        return None
    offsets = [offset for fourcc, _flags, offset, _length in entries if fourcc in ids]
    if not offsets:
        return None
    # Offsets are relative to the 'movi' type field (the specification) or, in some writers'
    # files, absolute; FFmpeg's demuxer tells them apart the same way.
    base = 0 if offsets[0] >= movi else movi
    headers = [base + offset for offset in offsets]
    if any(b <= a for a, b in itertools.pairwise(headers)) or headers[-1] + 8 > size:
        return None
    # The index must point at the chunks it names: check its first and last entries.
    for header in (headers[0], headers[-1]):
        f.seek(header)
        if f.read(4) not in ids:
            return None
    return {header + 8: frame for frame, header in enumerate(headers)}
