"""A fleet of simulated actuators for ``ema gateway --simulate N``, demos and tests.

Node ``k`` has id ``k`` and serial ``k + 1`` (actuator ``EMA-000<k+1>``). Its parameters are the
reference actuator's with a seeded manufacturing spread (``spread`` relative std on R, L, D, J and
on Kt = Ke together, so that the SI identity Kt = Ke still holds), then aged by its story.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from actuator.model.params import REFERENCE, PhysicalParams
from actuator.model.thermal import ALPHA_COPPER, BETA_NDFEB, Thermal
from gateway.can.protocol import MAX_NODES
from gateway.sim.config import NodeConfig
from gateway.sim.stories import HealthStory, parse_story
from gateway.sim.thermal import ThermalEnvironment, parse_thermal

__all__ = ["simulated_fleet", "unit_params"]


def unit_params(k: int, seed: int, spread: float = 0.03) -> PhysicalParams:
    """The as-built parameters of unit ``k`` of a fleet made with ``seed``."""
    g = np.random.default_rng([seed, k]).standard_normal(5)
    f = [max(0.5, 1.0 + spread * float(x)) for x in g]
    return REFERENCE.scaled(R=f[0], L=f[1], D=f[2], J=f[3], Kt=f[4], Ke=f[4])


def simulated_fleet(
    n: int,
    *,
    seed: int = 0,
    stories: Sequence[str] = ("healthy",),
    ageing_rate: float = 1.0,
    spread: float = 0.03,
    age_days: float = 0.0,
    thermal: str = "none",
) -> list[NodeConfig]:
    """``n`` node configurations (1-16).

    Parameters
    ----------
    n : int
        Number of nodes.
    seed : int
        Seed of the spread and of the sensor noise.
    stories : sequence of str
        One story for all, or one per node (`gateway.sim.stories.parse_story`).
    ageing_rate : float
        Days of ageing per day of node time.
    spread : float
        Relative std of the manufacturing spread.
    age_days : float
        Age of every node at power-up [days] (a demo continues a seeded history).
    thermal : str
        The units' temperature (`gateway.sim.thermal.parse_thermal`): ``none`` (no sensor),
        ``day`` or ``day:MEAN:AMPLITUDE:RISE``; each unit's coefficients get a spread too (2 % on
        alpha_R, 5 % on beta_K) and its working day starts a little later than the previous one's.

    Raises
    ------
    ValueError
        One line, for a bad count or story.
    """
    if not 1 <= n <= MAX_NODES:
        raise ValueError(f"--simulate takes 1 to {MAX_NODES} nodes (one bus), got {n}")
    if age_days < 0:
        raise ValueError(f"the start age cannot be negative, got {age_days:g} days")
    if len(stories) not in (1, n):
        raise ValueError(f"give one story for all nodes or one per node ({n}), got {len(stories)}")
    env = parse_thermal(thermal)
    out = []
    for k in range(n):
        story: HealthStory = parse_story(stories[k if len(stories) == n else 0], unit_params(k, seed, spread))
        out.append(
            NodeConfig(
                node_id=k,
                serial_number=k + 1,
                story=story,
                age_days=age_days,
                ageing_rate=ageing_rate,
                seed=seed * 1000 + k,
                thermal=_unit_thermal(env, k, seed),
            )
        )
    return out


def _unit_thermal(env: ThermalEnvironment | None, k: int, seed: int) -> ThermalEnvironment | None:
    if env is None:
        return None
    g = np.random.default_rng([seed, k, 13]).standard_normal(2)
    coefficients = Thermal(ALPHA_COPPER * (1 + 0.02 * float(g[0])), BETA_NDFEB * (1 + 0.05 * float(g[1])))
    start, end = env.work_hours
    shift = (k % 4) * 0.5  # shifts of half an hour: not every unit at work at once
    return replace(env, coefficients=coefficients, work_hours=(start + shift, end + shift))
