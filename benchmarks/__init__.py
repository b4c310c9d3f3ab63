"""Speed and memory figures, printed side by side (``make bench``); never asserted in tests."""
