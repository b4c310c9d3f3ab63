"""COWALK-Mobile 2 server: sessions, settings, recording and live fan-out."""
