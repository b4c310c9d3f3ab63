"""COWALK-Mobile 2 device bridge: CANopen telemetry to the server (see issue 4)."""
