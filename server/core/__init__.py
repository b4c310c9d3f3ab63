"""Configuration, security primitives and the clock."""
