"""What the simulator, the autopilot and the ground-station tools share: the flight plane's
geodesy (``geo``) and the flight-mode vocabulary with its MAVLink numbers (``modes``).

Nothing here imports from ``simulator``, ``autopilot`` or ``gcs_tools`` (tests/test_architecture.py).
"""
