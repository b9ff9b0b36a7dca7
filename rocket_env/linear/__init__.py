"""Linear models of the nonlinear simulator, control loops and their margins.

- :mod:`~rocket_env.linear.numerical`: generic trim, numerical linearisation, ``StateSpace`` and
  discretisation (seed 003 3.6-3.7).
- :mod:`~rocket_env.linear.rocket_model`: the rocket's pitch-plane linear model at a time of the burn.
- :mod:`~rocket_env.linear.loops`: closed and open loops of a controller around that model.
- :mod:`~rocket_env.linear.margins`: gain, phase and delay margins valid for unstable plants.
- :mod:`~rocket_env.linear.burn_margins`: those margins along the whole burn, densely and fast (the
  check every margin statement and the tuners' margin constraint use).
"""
