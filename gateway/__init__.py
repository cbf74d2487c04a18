"""The gateway: CAN protocol, simulated actuator nodes, perturbation-test capture, store and forward.

See docs/gateway.md. ``ema gateway`` (ema/cli_gateway.py) wires the pieces together.
"""

__all__: list[str] = []
