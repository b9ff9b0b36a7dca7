"""Controller design on the simulator: PID gain search and the linear baselines.

- :mod:`tuners.objective`: the shared cost of PID gain sets over a scenario set's episodes, flown
  as one batch, with optional loop-margin constraints.
- :mod:`tuners.search`: grid and Bayesian (BoTorch) search, seeded and checkpointed.
- :mod:`tuners.tune`: the rocketeer's entry point: tune, validate on held-out episodes, write the
  result.
- :mod:`tuners.lqr`: discrete LQR on the rocket's linear models, scheduled along the burn.
- :mod:`tuners.robust`: one state-feedback gain for a polytope of rocket models (LMIs, cvxpy).

Nothing is imported here, so ``import tuners`` stays light (torch and cvxpy load on use).
"""
