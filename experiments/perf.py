"""Speed benchmarks: physics substeps per second, single rocket and batched, and the
compile / cached start-up times. Figures are measured here, in one run; nothing is typed in."""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time

import numpy as np

FLOOR_SINGLE = 250_000  # rocket-substeps/s on the 2-core reference machine
FLOOR_BATCH = 600_000


def _kernel_rate(n: int, parallel: bool, n_sub: int, reps: int, t_start_s: float = 0.2) -> float:
    """Rocket-substeps per second of the compiled kernel on the default rocket in powered flight."""
    from rocket_env.config import load_rocket
    from rocket_env.physics.model import build_model
    from rocket_env.physics.params import P_WIND
    from rocket_env.sim.kernel import SimRows, StepOptions, advance_parallel, advance_serial
    from rocket_env.sim.state import N_EVENTS, N_LOG, initial_states

    model = build_model(load_rocket(None))
    p = model.batch_params(n, theta0_rad=np.linspace(-0.02, 0.02, n))
    gusts = np.random.default_rng(0).standard_normal((n, 200)) * 0.1
    kernel = advance_parallel if parallel else advance_serial
    dt = model.rocket.simulation.physics_dt_s
    step0 = int(round(t_start_s / dt))
    opts = StepOptions(dt_s=float(dt), integrator=0, stop_on_tumble=False, stop_at_apogee=False)
    best = float("inf")
    for _ in range(reps + 1):  # the first pass warms the caches
        rows = SimRows(states=initial_states(p), params=p, gusts=gusts, cmds=np.zeros(n), winds=p[:, P_WIND].copy(),
                       events=np.full((n, N_EVENTS), -1.0), log=np.zeros((n, N_LOG)))
        t0 = time.perf_counter()
        kernel(tuple(rows), step0, n_sub, False, tuple(opts), tuple(model.tables))  # as simulate() passes them
        best = min(best, time.perf_counter() - t0)
    return n * n_sub / best


_STARTUP = (
    "import time, sys; t0 = time.perf_counter()\n"
    "from rocket_env.config import load_rocket\n"
    "from rocket_env.flight_computer.controllers import SeedPID\n"
    "from rocket_env.sim import simulate\n"
    "import numpy as np\n"
    "r = load_rocket(None)\n"
    "simulate(r, SeedPID.for_rocket(r), n=1, rng=np.random.default_rng(0), duration_s=0.02)\n"
    "simulate(r, SeedPID.for_rocket(r), n=8, rng=np.random.default_rng(0), duration_s=0.02)\n"
    "print(time.perf_counter() - t0)\n"
)


def startup_times() -> tuple[float, float]:
    """(first-compile s, cached s): a fresh interpreter importing, building the default rocket and
    flying its first ticks, once with an empty numba cache and once with that cache filled."""
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        out = []
        for _ in range(2):
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-c", _STARTUP], env=env, check=True, capture_output=True, text=True)
            out.append(time.perf_counter() - t0)
    return out[0], out[1]


def physics_benchmark(batch: int = 1024, quick: bool = False, startup: bool = True) -> dict[str, float]:
    """Measure the physics throughput and start-up times; returns the figures (JSON keys)."""
    n_single = 2000 if quick else 4000
    n_batch = 200 if quick else 1000
    reps = 2 if quick else 4
    res = {
        "single_substeps_per_s": _kernel_rate(1, False, n_single, reps),
        "batch_size": float(batch),
        "batch_substeps_per_s": _kernel_rate(batch, True, n_batch, reps),
        "batch_serial_substeps_per_s": _kernel_rate(batch, False, n_batch, reps),
        "threads": float(__import__("numba").get_num_threads()),
        "floor_single_substeps_per_s": float(FLOOR_SINGLE),
        "floor_batch_substeps_per_s": float(FLOOR_BATCH),
    }
    res["parallel_speedup"] = res["batch_substeps_per_s"] / res["batch_serial_substeps_per_s"]
    if startup:
        first, cached = startup_times()
        res["first_compile_startup_s"] = first
        res["cached_startup_s"] = cached
    return res


def format_physics(res: dict[str, float]) -> str:
    lines = [
        "physics substep benchmark (default rocket, full model, RK4 at the physics step)",
        f"  single rocket      : {res['single_substeps_per_s']:>12,.0f} substeps/s   (floor {FLOOR_SINGLE:,})",
        f"  batch of {int(res['batch_size']):<5d}    : {res['batch_substeps_per_s']:>12,.0f} rocket-substeps/s"
        f"   (floor {FLOOR_BATCH:,}; {int(res['threads'])} threads;"
        f" x{res['batch_substeps_per_s'] / res['single_substeps_per_s']:.2f} the single-rocket rate)",
        f"  same batch, 1 core : {res['batch_serial_substeps_per_s']:>12,.0f} rocket-substeps/s"
        f"   (the serial batch kernel; parallel over it x{res['parallel_speedup']:.2f})",
    ]
    if "cached_startup_s" in res:
        lines += [
            f"  start-up to flying : {res['first_compile_startup_s']:.2f} s with an empty compile cache,"
            f" {res['cached_startup_s']:.2f} s cached",
        ]
    ok = res["single_substeps_per_s"] >= FLOOR_SINGLE and res["batch_substeps_per_s"] >= FLOOR_BATCH
    lines.append("  floors: " + ("met" if ok else "NOT MET"))
    return "\n".join(lines)


# --- env throughput -------------------------------------------------------------------------------------

FLOOR_SCALAR_ENV = 10_000  # steps/s via gymnasium.make
FLOOR_VECTOR_ENV = 60_000  # env-steps/s, 1024 rockets


def _scalar_rate(env, action_for, seconds: float) -> float:
    """Steps per second of a gymnasium.make env, resetting at episode ends (resets included)."""
    env.reset(seed=0)
    n, t0 = 0, time.perf_counter()
    while True:
        for _ in range(200):
            _, _, term, trunc, _ = env.step(action_for(n))
            n += 1
            if term or trunc:
                env.reset()
        elapsed = time.perf_counter() - t0
        if elapsed >= seconds:
            return n / elapsed


def _vector_rate(step, reset, num_envs: int, actions: np.ndarray, seconds: float) -> float:
    reset()
    step(actions)  # warm
    n, t0 = 0, time.perf_counter()
    while True:
        for _ in range(10):
            step(actions)
            n += 1
        elapsed = time.perf_counter() - t0
        if elapsed >= seconds:
            return n * num_envs / elapsed


def env_benchmark(env_id: str = "RocketEnv/TVCHold-v0", num_envs: int = 1024,
                  quick: bool = False) -> dict[str, float | str]:
    """Env steps per second: the scalar env and CartPole through ``gymnasium.make`` (so with the
    default wrappers), the native vector env and the SB3 adapter with ``num_envs`` rockets; one
    env step is one flight-computer period (10 physics substeps on the default rocket)."""
    import gymnasium as gym

    import rocket_env  # noqa: F401
    from rocket_env.envs import make_sb3_vec_env
    from rocket_env.envs.vector import RocketVectorEnv

    seconds = 0.25 if quick else 2.0
    rng = np.random.default_rng(0)
    table = rng.uniform(-0.3, 0.3, (1024, 1)).astype(np.float32)
    env = gym.make(env_id)
    scalar = max(_scalar_rate(env, lambda k: table[k % 1024], seconds) for _ in range(2))
    cart = gym.make("CartPole-v1")
    cartpole = max(_scalar_rate(cart, lambda k: k & 1, seconds) for _ in range(2))
    actions = rng.uniform(-0.3, 0.3, (num_envs, 1)).astype(np.float32)
    venv = gym.make_vec(env_id, num_envs=num_envs)
    vector = max(_vector_rate(venv.step, lambda: venv.reset(seed=0), num_envs, actions, seconds) for _ in range(2))
    sb3 = make_sb3_vec_env(env_id, n_envs=num_envs, seed=0)
    sb3_rate = max(_vector_rate(sb3.step, sb3.reset, num_envs, actions, seconds) for _ in range(2))
    unwrapped = venv.unwrapped
    assert isinstance(unwrapped, RocketVectorEnv)
    substeps = unwrapped.task.rocket.simulation.substeps
    return {
        "env_id": env_id,
        "scalar_steps_per_s": scalar,
        "vector_num_envs": float(num_envs),
        "vector_env_steps_per_s": vector,
        "sb3_vec_env_steps_per_s": sb3_rate,
        "cartpole_steps_per_s": cartpole,
        "scalar_over_cartpole": scalar / cartpole,
        "vector_over_cartpole": vector / cartpole,
        "physics_substeps_per_env_step": float(substeps),
        "threads": float(__import__("numba").get_num_threads()),
        "floor_scalar_steps_per_s": float(FLOOR_SCALAR_ENV),
        "floor_vector_env_steps_per_s": float(FLOOR_VECTOR_ENV),
    }


def format_env(res: dict) -> str:
    n = int(res["vector_num_envs"])
    ok = res["scalar_steps_per_s"] >= FLOOR_SCALAR_ENV and res["vector_env_steps_per_s"] >= FLOOR_VECTOR_ENV
    return "\n".join([
        f"env step benchmark ({res['env_id']}; one step = {int(res['physics_substeps_per_env_step'])} physics "
        "substeps)",
        f"  scalar env (gymnasium.make) : {res['scalar_steps_per_s']:>10,.0f} steps/s      (floor {FLOOR_SCALAR_ENV:,};"
        f" x{res['scalar_over_cartpole']:.2f} CartPole)",
        f"  vector env, {n:<5d} rockets  : {res['vector_env_steps_per_s']:>10,.0f} env-steps/s  (floor "
        f"{FLOOR_VECTOR_ENV:,}; x{res['vector_over_cartpole']:.2f} CartPole; {int(res['threads'])} threads)",
        f"  SB3 adapter, {n:<5d} rockets : {res['sb3_vec_env_steps_per_s']:>10,.0f} env-steps/s",
        f"  CartPole-v1 (gymnasium.make): {res['cartpole_steps_per_s']:>10,.0f} steps/s      (reference, same run)",
        "  floors: " + ("met" if ok else "NOT MET"),
    ])


# --- references and the tuner -------------------------------------------------------------------

_PLAIN = (
    "import time\n"
    "import numpy as np\n"
    "from experiments.perf import _kernel_rate\n"
    "print(_kernel_rate(1, False, {n}, 1))\n"
)


def plain_python_rate(n_substeps: int = 300) -> float:
    """Substeps/s of the very same physics code run as plain Python + numpy (numba's JIT off, in a
    fresh interpreter): the reference the compiled kernel is measured against."""
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    res = subprocess.run([sys.executable, "-c", _PLAIN.format(n=n_substeps)], env=env, check=True,
                         capture_output=True, text=True)
    return float(res.stdout.strip().splitlines()[-1])


def tuner_speed(candidates: int = 32, quick: bool = False) -> dict[str, float]:
    """Objective throughput: a generation of PID candidates x the default scenario set's tuning
    episodes, flown as one batch (candidate evaluations/s and episode-steps/s)."""
    from rocket_env.config import load_rocket
    from rocket_env.envs.scenarios import load_scenarios, scenario_path
    from tuners.objective import Objective

    rocket = load_rocket(None)
    scen = load_scenarios(scenario_path(None, rocket))
    ob = Objective(rocket, scen)
    n = 8 if quick else candidates
    rng = np.random.default_rng(0)
    x = np.exp(rng.uniform(np.log([0.3, 0.02, 0.05]), np.log([3.0, 1.0, 0.6]), (n, 3)))
    ob.evaluate(x[:1])  # warm
    t0 = time.perf_counter()
    ob.evaluate(x)
    wall = time.perf_counter() - t0
    tasks, _, _ = scen.rows("tune")
    steps = n * sum(t.episode_ticks for t in tasks)
    return {"tuner_candidates": float(n), "tuner_episodes_per_candidate": float(len(tasks)),
            "tuner_evaluations_per_s": n / wall, "tuner_env_steps_per_s": steps / wall, "tuner_generation_s": wall}


def perf_all(quick: bool = False, batch: int = 1024) -> dict:
    """Every speed figure of the project in one run, each beside its reference."""
    res: dict = {"physics": physics_benchmark(batch=batch, quick=quick, startup=not quick)}
    res["physics"]["plain_python_substeps_per_s"] = plain_python_rate(150 if quick else 400)
    res["physics"]["single_over_plain_python"] = (res["physics"]["single_substeps_per_s"]
                                                  / res["physics"]["plain_python_substeps_per_s"])
    res["env"] = env_benchmark(num_envs=batch, quick=quick)
    res["tuner"] = tuner_speed(quick=quick)
    res["tuner"]["env_steps_over_cartpole"] = res["tuner"]["tuner_env_steps_per_s"] / res["env"]["cartpole_steps_per_s"]
    return res


def format_all(res: dict) -> str:
    p, t = res["physics"], res["tuner"]
    lines = [format_physics(p),
             f"  plain Python+numpy : {p['plain_python_substeps_per_s']:>12,.0f} substeps/s   (the same code, JIT off;"
             f" compiled single rocket x{p['single_over_plain_python']:.0f})",
             "", format_env(res["env"]), "",
             "tuner objective (one generation of PID candidates x the default set's tuning episodes, one batch)",
             f"  {int(t['tuner_candidates'])} candidates x {int(t['tuner_episodes_per_candidate'])} episodes in "
             f"{t['tuner_generation_s']:.2f} s: {t['tuner_evaluations_per_s']:.1f} candidate evaluations/s, "
             f"{t['tuner_env_steps_per_s']:,.0f} env-steps/s (x{t['env_steps_over_cartpole']:.2f} CartPole)"]
    return "\n".join(lines)
