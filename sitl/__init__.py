"""Wiring: scenario files, the run loops (in process and over MAVLink), their processes, outputs and reports."""
