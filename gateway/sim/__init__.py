"""Simulated actuator nodes on the CAN bus, for ``ema gateway --simulate N``, demos and tests.

- ``config``: what a node is (`NodeConfig`: ids, true parameters, story, sensors, rates, faults);
- ``node``: a node speaking the EMA protocol on its own clock (`SimulatedNode`), pure: frames in,
  frames out, time given by the caller;
- ``host``: several nodes on one python-can bus (`NodeHost`);
- ``plant``: the physics inside a node, the common model under a voltage or a current demand;
- ``stories``: how a node's true parameters change with age (`HealthStory`, `parse_story`);
- ``fleet``: a fleet of simulated nodes (`simulated_fleet`).

Public names: ``__all__`` below, importable from ``gateway.sim``.
"""

from gateway.sim.config import NodeConfig
from gateway.sim.fleet import simulated_fleet, unit_params
from gateway.sim.host import NodeHost
from gateway.sim.node import SimulatedNode, TestTrace
from gateway.sim.plant import CurrentDemand, Demand, ModelPlant, Plant, PlantState, Sensors, VoltageDemand
from gateway.sim.stories import FrictionGrowth, HealthStory, Healthy, WindingDegradation, parse_story

__all__ = [
    "CurrentDemand",
    "Demand",
    "FrictionGrowth",
    "HealthStory",
    "Healthy",
    "ModelPlant",
    "NodeConfig",
    "NodeHost",
    "Plant",
    "PlantState",
    "Sensors",
    "SimulatedNode",
    "TestTrace",
    "VoltageDemand",
    "WindingDegradation",
    "parse_story",
    "simulated_fleet",
    "unit_params",
]
