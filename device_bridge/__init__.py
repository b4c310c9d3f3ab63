"""COWALK-Mobile 2 device bridge: CANopen telemetry to the server, commands from it to the controller."""
