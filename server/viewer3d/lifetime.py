"""When a session's 3D scene is closed (pure functions; ``scene.Viewer3D`` applies them).

A scene holds nothing that is not rebuilt on demand (the page, its WebSocket or a follow/replay request
starts it again), so an unwatched one is closed rather than kept: *idle* is no browser connected for
``idle_s`` since its last use (started, followed, replayed, or its last browser left). Past ``max_scenes``
the least recently used unwatched scene makes room for a new one; a scene a browser is connected to is never
closed to make room (its therapist would lose the view and the client would reconnect, forever taking turns),
so when every scene is watched a new one is refused instead.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass


@dataclass(frozen=True)
class SceneUse:
    """How one session's scene is used.

    Attributes:
        session_id: the session.
        browsers: browser WebSockets relayed to it now.
        last_used_s: when it was last used (monotonic clock, s).
    """

    session_id: int
    browsers: int
    last_used_s: float


def idle_scenes(uses: Iterable[SceneUse], now_s: float, idle_s: float) -> list[int]:
    """Sessions whose scene no browser has watched for ``idle_s`` (oldest use first)."""
    idle = [use for use in uses if use.browsers <= 0 and now_s - use.last_used_s >= idle_s]
    return [use.session_id for use in sorted(idle, key=lambda use: use.last_used_s)]


def room_for_one(uses: Iterable[SceneUse], max_scenes: int) -> list[int] | None:
    """Scenes to close so that one more fits within ``max_scenes`` (least recently used unwatched first).

    Returns:
        The sessions whose scenes to close (empty when there is room), or None when only watched scenes
        could make room.
    """
    if max_scenes < 1:
        raise ValueError(f"max_scenes must be at least 1, not {max_scenes}")
    listed = list(uses)
    excess = len(listed) + 1 - max_scenes
    if excess <= 0:
        return []
    unwatched = sorted((use for use in listed if use.browsers <= 0), key=lambda use: use.last_used_s)
    if len(unwatched) < excess:
        return None
    return [use.session_id for use in unwatched[:excess]]
