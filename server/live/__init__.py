"""Live telemetry inside the server: the hub between the device link, the recorder and the browsers."""
