"""Identification: from a perturbation test to the six physical parameters, and the control model.

- ``signals``, ``perturbation``: the test signal (band-limited noise, PRBS) and the test's design and run;
- ``sriv``, ``refine``: SRIV estimation of the transfer functions, maximum-likelihood refinement;
- ``physics``: the algebraic transform between transfer functions and physical parameters;
- ``acceptance``: the rules deciding whether a record supports an estimate;
- ``analysis``: the five steps of the analysis, record in, estimate out;
- ``records``: a validated record into the analysis, a simulation or arrays into a record;
- ``experiments``: the paper's condition-monitoring experiments on the simulator;
- ``closed_loop``: identification of the control model from closed-loop demand and position.
"""
