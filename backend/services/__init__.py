"""The backend's work behind the routes, with no web framework or HTTP type inside.

- ``ingest``: store an upload idempotently (its analysis, the actuator's health), register actuators;
- ``analysis``: parse and analyse uploads in a process pool;
- ``health``: baselines, assessment, thresholds, the trend, forecasts;
- ``alarms``: the ISA-18.2 alarm lifecycle;
- ``lookup``: the one way to load a row with its actuator, or say which is missing;
- errors are `contract.errors`'s `EmaError` and its kinds (`NotFound`, `Conflict`, `Invalid`), which
  `backend.errors` answers as RFC 9457 problems (404, 409, 422) in one place.
"""
