"""The contracts of EMA fleet health, in one package that needs pydantic and nothing else.

What users and the other packages rely on, written once:

- `contract.record`: the test record ``ema.test/1`` (model, validation, reading);
- `contract.loop_record`: the closed-loop record ``ema.loop/1``;
- `contract.vocabulary`: parameter names and units, statuses, alarm states, fault families, the
  actuator-id rule;
- `contract.limits`: the detector settings' ranges and the other shared bounds;
- `contract.errors`: `EmaError` and its kinds `NotFound`, `Conflict`, `Invalid`, which the
  services raise and the backend answers as problems (404, 409, 422);
- `contract.atomic`: the one atomic, fsynced file write every writer of the product uses;
- `contract.api`: the REST API's request and answer bodies.

Layers (enforced by import-linter, ``make lint``): `contract` <- `actuator` <- `backend`, `gateway`
<- `ema`. Nothing here imports numpy, a web framework, a database or a CAN library, so a gateway
validates a record without loading scipy.
"""
