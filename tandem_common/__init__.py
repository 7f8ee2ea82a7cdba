"""What the simulator, the autopilot and the ground-station tools share:

- ``geo``: the flight plane's geodesy (``PlaneFrame``);
- ``modes``: the flight-mode vocabulary with its MAVLink numbers;
- ``controllers``: the controller names and their ``CTL_TYPE`` numbers;
- ``scenario``: the scenario file format (TOML, ``extends``, ``--set``, the built-in scenarios in
  ``scenarios/``); ``sections``: the sections more than one program reads (``[home]``,
  ``[initial]``, ``[autopilot]``);
- ``validate``: the one check of "a finite number, optionally in a range";
- ``mavlink``: pymavlink's dialect with the datagram helpers of the HIL link's two ends;
- ``mcap_log``: the MCAP writer set-up and JSON-schema helpers of the two flight logs.

Nothing here imports from ``simulator``, ``autopilot`` or ``gcs_tools`` (tests/test_architecture.py).
"""
