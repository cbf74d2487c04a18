"""The model of an electro-mechanical actuator: parameters, state space, simulator, drive.

- ``params``: the six physical parameters, the known constants, the drive limits, the reference actuator;
- ``statespace``: the continuous state space, the exact ZOH discretisation, transfer functions;
- ``simulate``: the simulator (ZOH voltage input, limits, Coulomb friction, sensor noise, ADC);
- ``drive``: the plant seen by the position loop (the drive's PI current loop) and sensor faults.
"""
