"""The live position loop over CAN: one ``actuator.control.loop.ControlStep`` per closed-loop actuator.

``loops``: the loops; ``loop_test``: the closed-loop identification test that runs on a loop.
"""
