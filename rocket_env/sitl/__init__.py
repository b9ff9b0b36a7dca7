"""External flight code in the loop (SITL) and flight-code export.

- :mod:`~rocket_env.sitl.protocol`: the line protocol, its errors and :class:`LineProgram`.
- :mod:`~rocket_env.sitl.transports`: a child process's pipes or a serial port.
- :mod:`~rocket_env.sitl.python_flight`: flight code written as a Python module.
- :mod:`~rocket_env.sitl.runner`: :func:`run_sitl`, one rocket flown by an external program.
- :mod:`~rocket_env.sitl.export`: the tuned PID as C / Arduino flight code.
"""
