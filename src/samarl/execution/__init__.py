"""Execution layer: action mapper, PID autopilot, actuator limits, Error_flag (docs/environment.md: Execution)."""
