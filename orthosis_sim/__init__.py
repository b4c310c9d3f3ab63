"""The simulated COWALK-Mobile 2 on the CAN bus: CANopen nodes served from the simulator (issue 4)."""
