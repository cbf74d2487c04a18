"""The live position loop over CAN: one ``actuator.control.loop.ControlStep`` per closed-loop actuator."""
