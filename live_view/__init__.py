"""The live Rerun view of a position loop and its fault flags, behind a thin adapter.

A package of its own, outside ``gateway/``, because it serves two callers: the live loop of
``ema gateway --rerun`` and the offline ``ema scenario --rerun``. It depends on ``actuator`` (the loop's
output) and on the Rerun SDK, and on nothing of the gateway.

- ``view``: the adapter (modes, rows, the viewer's URL);
- ``process``: the view in a process of its own, so that logging never stalls the 1 kHz loop.
"""
