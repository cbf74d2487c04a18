"""The CiA 402 profile of the gateway: standard CANopen servo drives through the ``canopen`` stack.

``ema gateway --profile cia402`` finds drives by their NMT heartbeats, names them from their
identity object (0x1018), reads their constants by SDO, maps the cyclic data to PDOs at the test
rate, walks the CiA 402 state machine (``canopen.BaseNode402``) to OPERATION ENABLED, runs the
perturbation test on SYNC, and returns the drive to the state it found. See docs/gateway.md
("CiA 402 drives").

| module | what it does |
|---|---|
| `eds` | the drive's EDS (``canopen.import_od``) checked for the objects the profile needs |
| `vendors` | vendor-specific objects (voltage mode, winding temperature) from ``vendors.toml`` |
| `drive_config` | the per-actuator config file: constants CiA 402 does not define |
| `scaling` | raw object values to SI units from the drive's factor objects |
| `sim_drive` | simulated CiA 402 drives (``canopen.LocalNode``) on the common model |
| `sync_cycle` | the SYNC master: demands out, TPDOs in, one sample per SYNC |
| `drive_test` | one test on one drive: configure, enable, run, restore, record |
| `record` | a test's samples as an ema.test/1 record, the same for the live test and its CAN log |
| `log_reader` | the tests of a saved CAN log of CiA 402 drives (`ema analyze --can-log`) |
| `identity` | a drive's identity, constants and test mode, read by SDO |
| `service` | discovery, schedule, spool and upload for a bus of CiA 402 drives |
| `requests`, `registry` | the backend's test requests; the actuator registry |
"""

__all__: list[str] = []
