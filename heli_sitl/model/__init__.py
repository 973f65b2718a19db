"""The HeLion nonlinear flight-dynamics model (Cai, Chen, Lee, Lum): one module per component.

``dynamics.derivatives`` composes the components into x_dot = f(x, u, p, e); ``integrate`` steps it
with RK4; ``trim``, ``linearize`` and ``hover_model`` analyse it. Parameters come from a vehicle
file through ``params.load_vehicle``.
"""
