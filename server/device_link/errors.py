"""Errors of the device link (all under the server's root, ``ServerError``)."""

from __future__ import annotations

from server.errors import ServerError


class DeviceLinkError(ServerError):
    """Base of the device link's errors."""


class LinkProtocolError(DeviceLinkError):
    """A bridge message that does not follow the link protocol (what was expected, what arrived)."""
