"""The simulated orthosis: plant (9-DOF dynamics), the DSP's 1 kHz controller, the wearer and the sensors."""
