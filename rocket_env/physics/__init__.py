"""Pure functions of one rocket state (seed 000, ids S0-*), compiled with numba.

Each module holds one concept: the atmosphere, body aerodynamics, fin aerodynamics, axial force,
the servo, and the equations of motion that combine them (``dynamics``). ``params`` lays out the
per-rocket parameter row; ``model`` packs a validated :class:`rocket_env.config.Rocket` into that
row and the shared tables the compiled code reads.
"""
