"""Scenario sets, benchmarks, reports and the ``rocket-env`` command line."""
