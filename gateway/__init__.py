"""The gateway: CAN protocol, simulated actuator nodes, perturbation-test capture, the live
position loops, store and forward. See docs/gateway.md.

- ``gateway.app``: THE composition root: `Gateway` builds a run from settings and a `GatewayPlan`
  (``ema gateway``, the benchmarks and the tests all build their gateway there);
- ``gateway.can``: the EMA protocol (``gateway/ema.dbc``), the bus, a test from its plan to its
  record, raw CAN logs;
- ``gateway.sim``: simulated actuator nodes on the bus;
- ``gateway.control``: the live 1 kHz PIP + FDIA loops over CAN;
- ``gateway.service``: discovery, the test schedule, the spool and the upload to the backend;
- ``runtime``: the run loops, on real or simulated time; ``clock``, ``jobs``, ``settings``: the
  clocks, the job workers and the ``EMA_*`` settings every part shares; ``observer``: the
  measurement hooks of a run.

The live Rerun view is not here but in ``live_view``: the offline ``ema scenario`` uses it too.
Layers: ``can`` <- ``sim``, ``control`` <- ``service`` <- ``app``; nothing here imports ``ema``.
"""

__all__: list[str] = []
