"""Position control: the PIP controller, sensor-fault tolerance (FDIA) and the closed loop.

- ``pip``: Proportional-Integral-Plus control designed from the common model;
- ``fdia``: sensor fault detection, isolation and accommodation with a bank of observers;
- ``loop``: one control step (observer bank, then PIP law) on one actuator;
- ``loop_experiment``: the paper's closed-loop experiment on the simulator;
- ``scenario``: closed-loop scenario files, validated and run in simulated time.
"""
