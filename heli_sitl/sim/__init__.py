"""The lockstep MAVLink SITL: environment, ground, rotor spool-up, sensors and the server loop.

``vehicle_sim`` composes the model with the environment, ground contact and rotor speed (physics
only); ``sensors`` turns the simulated vehicle into sensor readings; ``server`` is the I/O loop.
"""
