"""The server's end of the bridge link: the ``/api/v1/devices/link`` WebSocket and its supervision."""
