"""Fixed-step simulation of N rockets at once under a flight-computer clock.

- :mod:`~rocket_env.sim.state`: the state row of one rocket, events, logged channels.
- :mod:`~rocket_env.sim.laws`: the built-in control laws as compiled bundles (closed loop in the kernel).
- :mod:`~rocket_env.sim.kernel`: the compiled kernels that advance a batch by one period, or fly
  whole flights under a compiled law.
- :mod:`~rocket_env.sim.controller`: what a controller is given and the Controller protocols.
- :mod:`~rocket_env.sim.simulate`: :func:`simulate`, the Python driver, and its :class:`Flight`.
"""

from rocket_env.sim.controller import CompiledController, Controller, SensedState, TrueState
from rocket_env.sim.laws import ControlLaw
from rocket_env.sim.simulate import Flight, compiled_law, draw_gusts, gust_sample_count, simulate

__all__ = ["CompiledController", "ControlLaw", "Controller", "Flight", "SensedState", "TrueState", "compiled_law",
           "draw_gusts", "gust_sample_count", "simulate"]
