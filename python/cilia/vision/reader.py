"""Reading video files frame by frame (PyAV), remembering why decoding stopped.

Frame numbers follow the file, not the count of decoded frames: from the time stamps, or, for
an AVI file with an intra-only codec, from the file's own chunk index
(:func:`cilia.vision.avi_index.avi_frame_positions`), because FFmpeg's AVI demuxer renumbers
every frame after a damaged stretch. Frames a damaged file loses leave a gap in the numbers
(the extraction writes a flagged row for each).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from cilia.vision.avi_index import avi_frame_positions


class VideoFrames:
    """Grey frames of a video file via PyAV, remembering why decoding stopped."""

    def __init__(self, path: Path, *, threads: bool = True) -> None:
        import av  # imported here: only reading files needs PyAV

        self._av = av
        if not path.is_file():
            raise ValueError(f"video {str(path)!r} is not a file")
        try:
            self.container = av.open(str(path))
        except (av.error.FFmpegError, OSError, UnicodeDecodeError) as error:
            raise ValueError(f"cannot open video {str(path)!r}: {error}") from error
        if not self.container.streams.video:
            self.container.close()
            raise ValueError(f"{str(path)!r} has no video stream")
        self.stream = self.container.streams.video[0]
        # FFmpeg's own decoding threads, unless several readers share the cores (parallel
        # extraction runs one reader per worker process).
        self.stream.thread_type = "AUTO" if threads else "NONE"
        rate = self.stream.average_rate or self.stream.guessed_rate
        self.fps = float(rate) if rate else math.nan
        self.expected = int(self.stream.frames) or None
        # Frames that may be missing without calling the file truncated.
        self.slack = 0
        if self.expected is None and self.container.duration and math.isfinite(self.fps):
            # Matroska and others announce a duration, not a frame count: allow a frame of
            # rounding.
            self.expected = round(self.container.duration / 1e6 * self.fps) or None
            self.slack = 1
        # AVI: each packet's byte position names its frame (see the module notes).
        self.positions: dict[int, int] | None = None
        if "avi" in self.container.format.name.split(","):
            codec = self.stream.codec_context.codec
            if getattr(codec, "intra_only", False):
                self.positions = avi_frame_positions(path, self.stream.index)
            if self.positions is not None and self.expected not in (None, len(self.positions)):
                self.positions = None  # the index and the header disagree: trust neither
        if self.positions is not None:
            # One packet in, its frame out: no decoding threads, whose delay would hand a
            # packet's frame out with a later packet (intra-only decoding is fast anyway).
            self.stream.thread_type = "NONE"
        self.fault: str | None = None
        self.decoded = 0
        self.last_index = -1
        start = self.stream.start_time
        self.start = float(start * self.stream.time_base) if start is not None else 0.0

    def __iter__(self) -> Iterator[tuple[int, float, NDArray[np.uint8]]]:
        yield from self._frames()
        if (
            self.fault is None
            and self.expected is not None
            and self.last_index + 1 < self.expected - self.slack
        ):
            self.fault = (
                f"the file ends after {self.last_index + 1} frames but its header announces "
                f"{self.expected} (truncated?)"
            )

    def frames_from(self, start: int) -> Iterator[tuple[int, float, NDArray[np.uint8]]]:
        """Frames from number ``start`` on: a seek to the key frame at or before it, then
        decoding forward (frames before ``start`` are skipped). Needs time stamps; a decoding
        failure sets :attr:`fault`, the end of the file does not."""
        if start > 0 and math.isfinite(self.fps):
            target = self.start + (start - 0.5) / self.fps
            self.container.seek(
                int(target / self.stream.time_base), stream=self.stream, backward=True
            )
        for index, time, image in self._frames():
            if index >= start:
                yield index, time, image

    def _frames(self) -> Iterator[tuple[int, float, NDArray[np.uint8]]]:
        if self.positions is not None:
            yield from self._indexed_frames()
            return
        av = self._av
        iterator = self.container.decode(self.stream)
        previous: int | None = None
        while True:
            try:
                frame = next(iterator)
            except StopIteration:
                break
            except (av.error.FFmpegError, OSError, ValueError) as error:
                self.fault = f"decoding failed after {self.decoded} frames: {error}"
                break
            # The frame number follows the timestamp, so that frames a damaged file loses leave a
            # gap instead of shifting every later row.
            index = self.decoded if previous is None else previous + 1
            if frame.time is not None:
                time = float(frame.time)
                if math.isfinite(self.fps):
                    index = max(index, round((time - self.start) * self.fps))
            else:
                time = index / self.fps
            previous = index
            self.decoded += 1
            self.last_index = max(self.last_index, index)
            yield index, time, luma(frame)

    def _indexed_frames(self) -> Iterator[tuple[int, float, NDArray[np.uint8]]]:
        """Packet by packet (intra-only: one packet is one frame), numbered by the index."""
        av = self._av
        positions = self.positions
        assert positions is not None
        packets = self.container.demux(self.stream)
        while True:
            try:
                packet = next(packets)
            except StopIteration:
                break
            except (av.error.FFmpegError, OSError, ValueError) as error:
                self.fault = f"reading failed after {self.decoded} frames: {error}"
                break
            index = positions.get(packet.pos) if packet.pos is not None else None
            try:
                frames = packet.decode()
            except (av.error.FFmpegError, ValueError):
                continue  # a damaged frame: its number stays a gap
            for frame in frames:
                if index is None:
                    continue  # the demuxer resynchronised mid-chunk: no frame number (a gap)
                time = self.start + index / self.fps if math.isfinite(self.fps) else math.nan
                self.decoded += 1
                self.last_index = max(self.last_index, index)
                yield index, time, luma(frame)

    def close(self) -> None:
        self.container.close()


def luma(frame) -> NDArray[np.uint8]:
    """The grey image of a PyAV frame: its luma plane when it has one (no conversion)."""
    name = frame.format.name
    if name in (
        "gray",
        "yuv420p",
        "yuvj420p",
        "yuv422p",
        "yuvj422p",
        "yuv444p",
        "yuvj444p",
        "nv12",
    ):
        plane = frame.planes[0]
        data = np.frombuffer(plane, dtype=np.uint8).reshape(frame.height, plane.line_size)
        return data[:, : frame.width]
    return frame.to_ndarray(format="gray")
