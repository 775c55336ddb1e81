"""How a recording is written (`RecorderOptions`): the frames' codec, the chunks' compression and
length, the visit maps' interval, and where the files are made (a writer thread, a child process,
or inline)."""

from __future__ import annotations

from dataclasses import dataclass

from objnav_data.errors import ObjnavError

IMAGE_CODECS = ("raw", "png", "jpeg")
WRITERS = ("thread", "process", "inline")
COMPRESSIONS = {"none": "", "zstd": "zstd", "lz4": "lz4"}


@dataclass(frozen=True)
class RecorderOptions:
    image_codec: str = "raw"  # raw | png | jpeg
    jpeg_quality: int = 90
    compression: str = "zstd"  # MCAP chunk compression: zstd (the default, by measurement: data/README.md) | lz4 | none
    flush_every: int = 4  # steps per chunk: the most a kill can lose of the episode in flight
    visits_every: int = 10  # visit-count grid every this many steps (and at the end)
    # where files are made: thread (an episode's whole file work on the recording's writer thread:
    # writer_thread.py; the default: it starts at once and runs everywhere), process (in a child
    # process: writer_process.py; the cheapest for the stepping side once its child has started,
    # ~0.4 s: data/README.md) or inline (in the stepping thread)
    writer: str = "thread"

    def __post_init__(self) -> None:
        if self.image_codec not in IMAGE_CODECS:
            raise ObjnavError(f"image codec must be one of {', '.join(IMAGE_CODECS)}, got {self.image_codec!r}")
        if self.compression not in COMPRESSIONS:
            raise ObjnavError(f"compression must be one of {', '.join(COMPRESSIONS)}, got {self.compression!r}")
        if self.writer not in WRITERS:
            raise ObjnavError(f"writer must be one of {', '.join(WRITERS)}, got {self.writer!r}")
        if self.flush_every < 1 or self.visits_every < 1:
            raise ObjnavError("flush_every and visits_every must be at least 1")
