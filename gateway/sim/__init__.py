"""Simulated actuator nodes on the CAN bus, for ``ema gateway --simulate N``, demos and tests.

- ``node``: a node speaking the EMA protocol on its own clock;
- ``plant``: the physics inside a node (the common model under a voltage or current demand);
- ``fleet``: a fleet of simulated nodes; ``stories``: how their true parameters change with age.
"""
