"""Session recording: one chunked, zstd-compressed MCAP file per therapy session, written live.

``service.RecordingService`` is the entry point; ``recorder.SessionRecorder`` writes one file,
``channels`` holds the channel layout and schemas, ``recovery`` repairs files cut short by a crash.
"""
