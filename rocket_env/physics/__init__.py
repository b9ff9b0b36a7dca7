"""Pure functions of one rocket state (seed 000, ids S0-*), compiled with numba.

Each module holds one concept: the atmosphere, body aerodynamics, fin aerodynamics, axial force,
the servo, and the equations of motion that combine them. ``model`` packs a validated
:class:`rocket_env.config.Rocket` into the flat arrays the compiled code reads.
"""
