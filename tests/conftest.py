"""Shared fixtures: the built-in rockets (as shipped and calm), their compiled models, the
registered tasks and a seeded Generator.

Rocket, RocketModel and Task are frozen dataclasses, so one instance serves the whole session.
A model's arrays (``RocketModel.params``, the tables) are read-only (``build_model`` shares one
model per design): a test that changes one works on a copy, as ``model.params.copy()`` does.
"""

from __future__ import annotations

import numpy as np
import pytest
from fixtures.rockets import BUILTIN_ROCKETS, CALM, CALM_AIR

from rocket_env.config import Rocket, load_rocket
from rocket_env.envs.registration import ENV_KWARGS
from rocket_env.envs.task import Task, make_task
from rocket_env.physics.model import RocketModel, build_model
from rocket_env.threads import single_thread_blas

single_thread_blas()  # as the command line runs: the small-matrix linear algebra on one BLAS thread

# --- rockets -------------------------------------------------------------------------------------


@pytest.fixture(scope="session")
def rockets() -> dict[str, Rocket]:
    """The built-in rockets as shipped, by name (``tvc``, ``active_fins``, ``passive``)."""
    return {name: load_rocket(name) for name in BUILTIN_ROCKETS}


@pytest.fixture(scope="session")
def calm_rockets() -> dict[str, Rocket]:
    """The built-in rockets with the ``CALM`` overrides (no wind, gusts or misalignment), by name."""
    return {name: load_rocket(name, CALM) for name in BUILTIN_ROCKETS}


@pytest.fixture(scope="session")
def tvc_rocket(rockets) -> Rocket:
    """The default rocket (``load_rocket()`` is ``load_rocket("tvc")``)."""
    return rockets["tvc"]


@pytest.fixture(scope="session")
def fins_rocket(rockets) -> Rocket:
    return rockets["active_fins"]


@pytest.fixture(scope="session")
def passive_rocket(rockets) -> Rocket:
    return rockets["passive"]


@pytest.fixture(scope="session")
def calm_tvc_rocket(calm_rockets) -> Rocket:
    return calm_rockets["tvc"]


@pytest.fixture(scope="session")
def calm_fins_rocket(calm_rockets) -> Rocket:
    return calm_rockets["active_fins"]


@pytest.fixture(scope="session")
def calm_passive_rocket(calm_rockets) -> Rocket:
    return calm_rockets["passive"]


# --- compiled models -----------------------------------------------------------------------------


@pytest.fixture(scope="session")
def models(rockets) -> dict[str, RocketModel]:
    """``build_model`` of each built-in rocket as shipped, by name."""
    return {name: build_model(r) for name, r in rockets.items()}


@pytest.fixture(scope="session")
def calm_models(calm_rockets) -> dict[str, RocketModel]:
    """``build_model`` of each calm built-in rocket, by name."""
    return {name: build_model(r) for name, r in calm_rockets.items()}


@pytest.fixture(scope="session")
def tvc_model(models) -> RocketModel:
    return models["tvc"]


@pytest.fixture(scope="session")
def calm_tvc_model(calm_models) -> RocketModel:
    return calm_models["tvc"]


@pytest.fixture(scope="session")
def calm_air_tvc_model() -> RocketModel:
    """The TVC rocket in still air (``CALM_AIR``) that keeps its motor misalignment."""
    return build_model(load_rocket("tvc", CALM_AIR))


# --- registered tasks ----------------------------------------------------------------------------


@pytest.fixture(scope="session")
def tasks() -> dict[str, Task]:
    """``make_task(**ENV_KWARGS[id])`` for each registered env id (``"TVCHold-v0"``, ...)."""
    return {env_id: make_task(**kwargs) for env_id, kwargs in ENV_KWARGS.items()}


@pytest.fixture(scope="session")
def hold_task(tasks) -> Task:
    return tasks["TVCHold-v0"]


@pytest.fixture(scope="session")
def track_task(tasks) -> Task:
    return tasks["TVCTrack-v0"]


@pytest.fixture(scope="session")
def fins_track_task(tasks) -> Task:
    return tasks["FinsTrack-v0"]


# --- random numbers ------------------------------------------------------------------------------


@pytest.fixture
def rng() -> np.random.Generator:
    """A fresh Generator seeded 0 for each test (Generators carry state: never shared)."""
    return np.random.default_rng(0)
