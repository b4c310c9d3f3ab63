"""The gait-cycle report of a session, kept up to date while it runs (paper Figs. 9-10)."""
