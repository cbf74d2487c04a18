"""The actuator's mathematics, pure and I/O-free: no web, database, CAN or file access.

Four topics, one subpackage each, in the order a test record meets them:

- ``actuator.model``: the six physical parameters, the common state-space model, the simulator and
  the drive (current loop, sensor faults);
- ``actuator.identification``: the perturbation test and its analysis (SRIV, refinement, the algebraic
  transform to physical parameters, acceptance rules) and the closed-loop identification;
- ``actuator.health``: thresholds, change detection (CUSUM), health assessment and prognosis;
- ``actuator.control``: the PIP controller, the observer bank for sensor faults (FDIA), one control
  step of the loop and the closed-loop scenarios.

The layers only point down: ``model`` <- ``identification`` <- ``control``; ``health`` needs only
``model``.
"""
