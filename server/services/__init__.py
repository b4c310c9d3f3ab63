"""The clinic's rules: accounts, patients, devices, sessions, settings, alarms and audit."""
