"""The backend's work behind the routes, with no web framework or HTTP type inside.

- ``ingest``: store an upload idempotently (its analysis, the actuator's health), register actuators;
- ``analysis``: parse and analyse uploads in a process pool;
- ``health``: baselines, assessment, thresholds, forecasts; ``trend``: the trend they make;
- ``baselines``: which baseline an actuator's tests are compared with, and since when;
- ``alarms``: the ISA-18.2 alarm lifecycle; ``alarm_hysteresis``: when an alarm may clear or
  soften; ``alarm_timers``: shelving that ends, escalation of unacknowledged alarms;
- ``loop_trend``: the closed-loop tests' trend and alarms;
- ``public``: stored rows to the API's schemas (the routes answer with them, webhooks carry them);
- ``notify``: the webhook events of these changes, into the outbox;
- ``test_requests``: on-demand tests: asked, claimed by one gateway, completed;
- ``lookup``: the one way to load a row with its actuator, or say which is missing;
- errors are `contract.errors`'s `EmaError` and its kinds (`NotFound`, `Conflict`, `Invalid`), which
  `backend.errors` answers as RFC 9457 problems (404, 409, 422) in one place.
"""
