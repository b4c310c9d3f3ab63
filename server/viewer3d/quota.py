"""``SocketQuota``: how many 3D-view WebSockets each user holds, so that one user cannot watch every scene.

A watched scene is never closed to make room for another (``server.viewer3d.lifetime``), so a user who
keeps ``max_scenes`` old sockets open would leave everyone else refused. Each user may hold at most
``per_user`` sockets at once (over all sessions); past that their next socket is refused, never someone
else's.
"""

from __future__ import annotations

import threading

from server.errors import ConflictError

SOCKETS_PER_USER = 2
"""3D-view WebSockets one user may hold open at once (a session screen, and one more tab)."""


class TooManyViewsError(ConflictError):
    """The user already holds as many 3D-view sockets as one user may."""


class SocketQuota:
    """Counts each user's 3D-view sockets (thread-safe).

    Args:
        per_user: sockets one user may hold at once.
    """

    def __init__(self, per_user: int = SOCKETS_PER_USER) -> None:
        if per_user < 1:
            raise ValueError(f"a user needs at least one 3D-view socket, not {per_user}")
        self.per_user = per_user
        self._lock = threading.Lock()
        self._held: dict[int, int] = {}

    def held(self, user_id: int) -> int:
        """Sockets the user holds now."""
        with self._lock:
            return self._held.get(user_id, 0)

    def take(self, user_id: int) -> None:
        """One more socket for the user.

        Raises:
            TooManyViewsError: the user holds ``per_user`` already.
        """
        with self._lock:
            held = self._held.get(user_id, 0)
            if held >= self.per_user:
                raise TooManyViewsError(
                    f"you have {held} 3D views open, the most one user may: close one to open another"
                )
            self._held[user_id] = held + 1

    def give_back(self, user_id: int) -> None:
        """The user's socket ended."""
        with self._lock:
            held = self._held.get(user_id, 0) - 1
            if held > 0:
                self._held[user_id] = held
            else:
                self._held.pop(user_id, None)
