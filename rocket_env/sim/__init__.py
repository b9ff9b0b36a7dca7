"""Fixed-step simulation of N rockets at once under a flight-computer clock.

- :mod:`~rocket_env.sim.state`: the state row of one rocket, events, logged channels.
- :mod:`~rocket_env.sim.kernel`: the compiled kernels that advance a batch by one period.
- :mod:`~rocket_env.sim.controller`: what a controller is given and the Controller protocol.
- :mod:`~rocket_env.sim.simulate`: :func:`simulate`, the Python driver, and its :class:`Flight`.
"""

from rocket_env.sim.controller import Controller, SensedState, TrueState
from rocket_env.sim.simulate import Flight, draw_gusts, simulate

__all__ = ["Controller", "Flight", "SensedState", "TrueState", "draw_gusts", "simulate"]
