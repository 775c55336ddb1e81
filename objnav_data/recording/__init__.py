"""Recordings: one MCAP file per episode plus a Parquet index.

`schema` (messages, index columns, summary), `writer` (the recorder; its `options`, and
`episode_writer` with `episode_messages` for each episode's file), `reader` (`Recording`),
`repair` (verify and repair), `rollouts` (`objnav-record`'s engine), and the MCAP layer
(`mcap_write`, `mcap_scan`). The package exports the reader's API.
"""

from objnav_data.recording.reader import RecordedEpisode, Recording, RecordingError, read_episode, read_header

__all__ = ["RecordedEpisode", "Recording", "RecordingError", "read_episode", "read_header"]
