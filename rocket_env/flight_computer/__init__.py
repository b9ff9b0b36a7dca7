"""The flight computer: controllers, sensors and attitude estimators.

- :mod:`~rocket_env.flight_computer.controllers`: the seed PID and state feedback (the
  :class:`~rocket_env.sim.controller.Controller` protocol).
- :mod:`~rocket_env.flight_computer.sensors`: the one sensor model (gyro, accelerometer,
  barometer, GNSS), compiled for the env core and batched for Python callers.
- :mod:`~rocket_env.flight_computer.estimators`: gyro integration, complementary and Kalman filters.
"""
