"""COWALK-Mobile 2 domain package: mechanism maths, gait reference, design tools (numpy/scipy, no I/O)."""

__version__ = "0.1.0"
