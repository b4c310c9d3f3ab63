"""Whether a browser's ``Origin`` is this server's own or one of ``Settings.allowed_origins``."""

from __future__ import annotations

from urllib.parse import urlsplit

_DEFAULT_PORTS = {"http": 80, "https": 443, "ws": 80, "wss": 443}


def _host_port(scheme: str, netloc: str) -> tuple[str, int | None] | None:
    """``(host, port)`` of ``scheme://netloc`` with the scheme's default port filled in; None if malformed."""
    try:
        parts = urlsplit(f"{scheme}://{netloc}")
        port = parts.port
    except ValueError:
        return None
    if parts.hostname is None:
        return None
    return parts.hostname, port if port is not None else _DEFAULT_PORTS.get(scheme)


def origin_allowed(origin: str, host_header: str, allowed_origins: list[str]) -> bool:
    """Whether ``origin`` may act on this server.

    Args:
        origin: the ``Origin`` header (``scheme://host[:port]``; ``null`` from sandboxed or file pages).
        host_header: the request's ``Host`` header: the server as the browser addressed it.
        allowed_origins: ``Settings.allowed_origins`` (exact origins; ``*`` is refused by Settings).

    Returns:
        True if ``origin`` is listed or has the same host and port as ``host_header`` (the dashboard's own
        pages); any other port of the same host is another origin and is refused.
    """
    if origin in allowed_origins:
        return True
    parts = urlsplit(origin)
    if parts.scheme not in _DEFAULT_PORTS or not parts.netloc or not host_header:
        return False
    own = _host_port(parts.scheme, host_header)
    return own is not None and _host_port(parts.scheme, parts.netloc) == own


def referer_origin(referer: str) -> str | None:
    """The ``scheme://host[:port]`` of a ``Referer`` URL, or None if it has none."""
    parts = urlsplit(referer)
    if not parts.scheme or not parts.netloc:
        return None
    return f"{parts.scheme}://{parts.netloc}"
