"""Speed benchmarks: physics substeps per second (single rocket, batched, a whole flight through
``simulate()``), env steps per second, the tuner objective, the compile / cached start-up times
and the wall time of a ``rocket-env fly`` process; then the project's speed targets, each a ratio
of two figures of the same run. Figures are measured here, in one run; nothing is typed in."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

FLOOR_SINGLE = 250_000  # rocket-substeps/s on the 2-core reference machine
FLOOR_BATCH = 600_000


def child_env(**extra: str) -> dict[str, str]:
    """The environment of a timed child interpreter: this one's, with this project's root first on
    ``PYTHONPATH`` (so the child runs the very code measured here, whatever the working folder)
    and ``extra`` set."""
    root = str(Path(__file__).resolve().parent.parent)
    path = os.environ.get("PYTHONPATH")
    return dict(os.environ, PYTHONPATH=root + (os.pathsep + path if path else ""), **extra)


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


def flown_substeps(flight, substeps: int) -> int:
    """Physics substeps a :class:`~rocket_env.sim.simulate.Flight` actually flew: the ticks each rocket
    was active for, times ``substeps`` per tick. With the log on (simulate's default) ``n_ticks``
    counts the logged rows, the initial row included, so the flown ticks are ``n_ticks - 1``."""
    ticks = np.asarray(flight.n_ticks, dtype=np.int64)
    if flight.log.shape[1] > 0:
        ticks = ticks - 1
    return int(np.sum(ticks)) * int(substeps)


def simulate_rate(reps: int = 3) -> dict[str, float]:
    """Substeps/s of a whole default flight of the default rocket through ``simulate()``, called as
    a user calls it (``simulate(rocket, SeedPID.for_rocket(rocket), rng=...)``, the closed loop and
    the per-call set-up included); best of ``reps`` after one warm-up flight, which compiles and
    builds (or caches) what the call needs. Also returns the flight's wall time, its flown
    substeps and, for reference, the time ``build_model`` takes for a design it has not cached
    (what every call paid before the model was cached on the rocket's content)."""
    import dataclasses

    from rocket_env.config import load_rocket
    from rocket_env.flight_computer.controllers import SeedPID
    from rocket_env.physics.model import build_model
    from rocket_env.sim import simulate

    rocket = load_rocket(None)
    best, flight = float("inf"), None
    for _ in range(reps + 1):  # the first flight warms the caches
        t0 = time.perf_counter()
        flight = simulate(rocket, SeedPID.for_rocket(rocket), rng=np.random.default_rng(0))
        best = min(best, time.perf_counter() - t0)
    assert flight is not None
    substeps = flown_substeps(flight, rocket.simulation.substeps)
    build = float("inf")
    for k in range(2):  # a renamed copy is a new design to the cache: a real build
        fresh = dataclasses.replace(rocket, name=f"{rocket.name} (perf build {k} {time.perf_counter_ns()})")
        t0 = time.perf_counter()
        build_model(fresh)
        build = min(build, time.perf_counter() - t0)
    return {"simulate_substeps_per_s": substeps / best, "simulate_flight_s": best,
            "simulate_substeps": float(substeps), "simulate_build_model_s": build}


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
        env = child_env(NUMBA_CACHE_DIR=cache)
        out = []
        for _ in range(2):
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-c", _STARTUP], env=env, check=True, capture_output=True, text=True)
            out.append(time.perf_counter() - t0)
    return out[0], out[1]


def cached_startup_time() -> float:
    """Cached start-up (s) alone, as in :func:`startup_times` but with this environment's own numba
    cache (one warm-up run fills it): the cheap half, for quick runs."""
    cmd, env = [sys.executable, "-c", _STARTUP], child_env()
    subprocess.run(cmd, env=env, check=True, capture_output=True, text=True)  # warm-up
    t0 = time.perf_counter()
    subprocess.run(cmd, env=env, check=True, capture_output=True, text=True)
    return time.perf_counter() - t0


def physics_benchmark(batch: int = 1024, quick: bool = False, startup: bool = True,
                      cold_start: bool = True) -> dict[str, float]:
    """Measure the physics throughput, a whole flight through ``simulate()`` and the start-up
    times (``startup``; the first-compile one, with an empty numba cache, only with ``cold_start``);
    returns the figures (JSON keys)."""
    n_single = 2000 if quick else 4000
    n_batch = 200 if quick else 1000
    reps = 2 if quick else 4
    res = {
        "single_substeps_per_s": _kernel_rate(1, False, n_single, reps),
        "batch_size": float(batch),
        "batch_substeps_per_s": _kernel_rate(batch, True, n_batch, reps),
        # the serial batch is the slowest pass here and only the speed-up's reference: fewer repetitions
        "batch_serial_substeps_per_s": _kernel_rate(batch, False, n_batch, 2),
        "threads": float(__import__("numba").get_num_threads()),
        "floor_single_substeps_per_s": float(FLOOR_SINGLE),
        "floor_batch_substeps_per_s": float(FLOOR_BATCH),
    }
    res["parallel_speedup"] = res["batch_substeps_per_s"] / res["batch_serial_substeps_per_s"]
    res.update(simulate_rate(reps=2 if quick else 3))
    if startup and cold_start:
        res["first_compile_startup_s"], res["cached_startup_s"] = startup_times()
    elif startup:
        res["cached_startup_s"] = cached_startup_time()
    return res


# the load rule: a run's figures are taken to be depressed by other work when the 1-minute load average
# at the start (before this run's own threads) exceeds half the cores, or at the end exceeds the cores
# (this run uses at most one thread a core, so more than that is someone else's)
BUSY_START_FRACTION = 0.5


def machine_busy(figures: dict | None) -> bool:
    """Whether the load rule above says other work shared the machine (False without load figures)."""
    if not figures or "load_average" not in figures:
        return False
    (start, end), cores = figures["load_average"], figures.get("cpu_count") or 1
    return start > BUSY_START_FRACTION * cores or end > cores


def load_text(figures: dict) -> str:
    """``load 3.10 on 2 cores``: the larger 1-minute load average of the start and the end."""
    return f"load {max(figures['load_average']):.2f} on {figures.get('cpu_count') or 1} cores"


def floors_line(ok: bool, figures: dict | None = None) -> str:
    """``  floors: met`` / ``NOT MET``, naming the load when :func:`machine_busy` says it explains the miss."""
    if ok:
        return "  floors: met"
    if machine_busy(figures):
        assert figures is not None
        return f"  floors: NOT MET ({load_text(figures)}: the load likely explains it; rerun on an idle machine)"
    return "  floors: NOT MET"


def format_physics(res: dict[str, float], figures: dict | None = None) -> str:
    lines = [
        "physics substep benchmark (default rocket, full model, RK4 at the physics step)",
        f"  single rocket      : {res['single_substeps_per_s']:>12,.0f} substeps/s   (floor {FLOOR_SINGLE:,})",
        f"  batch of {int(res['batch_size']):<5d}    : {res['batch_substeps_per_s']:>12,.0f} rocket-substeps/s"
        f"   (floor {FLOOR_BATCH:,}; {int(res['threads'])} threads;"
        f" x{res['batch_substeps_per_s'] / res['single_substeps_per_s']:.2f} the single-rocket rate)",
        f"  same batch, 1 core : {res['batch_serial_substeps_per_s']:>12,.0f} rocket-substeps/s"
        f"   (the serial batch kernel; parallel over it x{res['parallel_speedup']:.2f})",
        f"  simulate(), flight : {res['simulate_substeps_per_s']:>12,.0f} substeps/s   (a whole default flight,"
        f" {int(res['simulate_substeps']):,} substeps in {res['simulate_flight_s']:.3f} s, SeedPID in the loop;"
        f" model cached; building it takes {res['simulate_build_model_s']:.3f} s)",
    ]
    if "first_compile_startup_s" in res:
        lines += [
            f"  start-up to flying : {res['first_compile_startup_s']:.2f} s with an empty compile cache,"
            f" {res['cached_startup_s']:.2f} s cached",
        ]
    elif "cached_startup_s" in res:
        lines.append(f"  start-up to flying : {res['cached_startup_s']:.2f} s cached (empty-cache compile not timed)")
    ok = res["single_substeps_per_s"] >= FLOOR_SINGLE and res["batch_substeps_per_s"] >= FLOOR_BATCH
    lines.append(floors_line(ok, figures))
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


def format_env(res: dict, figures: dict | None = None) -> str:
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
        floors_line(ok, figures),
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
    env = child_env(NUMBA_DISABLE_JIT="1")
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


def perf_all(quick: bool = False, batch: int = 1024, startup: bool = True) -> dict:
    """Every speed figure of the project in one run, each beside its reference. ``quick`` shortens
    every run, skips the first-compile start-up (an empty numba cache costs a full compile; the cached
    start-up is timed with this environment's own cache) and times the processes once after their
    warm-up instead of best of 3; ``startup`` False skips both start-up timings."""
    res: dict = {"physics": physics_benchmark(batch=batch, quick=quick, startup=startup, cold_start=not quick)}
    res["physics"]["plain_python_substeps_per_s"] = plain_python_rate(150 if quick else 400)
    res["physics"]["single_over_plain_python"] = (res["physics"]["single_substeps_per_s"]
                                                  / res["physics"]["plain_python_substeps_per_s"])
    res["env"] = env_benchmark(num_envs=batch, quick=quick)
    res["tuner"] = tuner_speed(quick=quick)
    res["tuner"]["env_steps_over_cartpole"] = res["tuner"]["tuner_env_steps_per_s"] / res["env"]["cartpole_steps_per_s"]
    res["processes"] = process_times(reps=1 if quick else 3)
    return res


def format_all(res: dict, figures: dict | None = None) -> str:
    p, t = res["physics"], res["tuner"]
    lines = [format_physics(p, figures),
             f"  plain Python+numpy : {p['plain_python_substeps_per_s']:>12,.0f} substeps/s   (the same code, JIT off;"
             f" compiled single rocket x{p['single_over_plain_python']:.0f})",
             "", format_env(res["env"], figures), "",
             "tuner objective (one generation of PID candidates x the default set's tuning episodes, one batch)",
             f"  {int(t['tuner_candidates'])} candidates x {int(t['tuner_episodes_per_candidate'])} episodes in "
             f"{t['tuner_generation_s']:.2f} s: {t['tuner_evaluations_per_s']:.1f} candidate evaluations/s, "
             f"{t['tuner_env_steps_per_s']:,.0f} env-steps/s (x{t['env_steps_over_cartpole']:.2f} CartPole)"]
    if "processes" in res:
        pr = res["processes"]
        reps, w = int(pr["process_repetitions"]), max(len(pr["fly_command"]), len(CARTPOLE_PROCESS_LABEL))
        lines += ["", f"processes (wall time, best of {reps} after a warm-up)",
                  f"  {pr['fly_command']:<{w}s} : {pr['fly_process_s']:.2f} s"
                  f"   (x{pr['fly_over_cartpole_process']:.2f} the CartPole process)",
                  f"  {CARTPOLE_PROCESS_LABEL:<{w}s} : {pr['cartpole_process_s']:.2f} s   (reference, same run)"]
    return "\n".join(lines)


# --- process wall times --------------------------------------------------------------------------

_CARTPOLE_PROCESS = "import gymnasium; gymnasium.make('CartPole-v1')"
CARTPOLE_PROCESS_LABEL = f'python -c "{_CARTPOLE_PROCESS}"'


def fly_command() -> tuple[list[str], str]:
    """The ``rocket-env fly --plot none`` command of this interpreter and how to show it: its console
    script when that sits beside ``sys.executable`` (an installed package), else
    ``python -m experiments.cli``."""
    script = Path(sys.executable).with_name("rocket-env.exe" if os.name == "nt" else "rocket-env")
    if script.is_file():
        return [str(script), "fly", "--plot", "none"], "rocket-env fly --plot none"
    cmd = [sys.executable, "-m", "experiments.cli", "fly", "--plot", "none"]
    return cmd, "python -m experiments.cli fly --plot none"


def _process_s(cmd: list[str], reps: int, env: dict[str, str]) -> float:
    """Best wall time (s) of ``reps`` runs of ``cmd`` after one warm-up run (which fills the numba
    cache and the OS file cache)."""
    best = float("inf")
    for k in range(reps + 1):
        t0 = time.perf_counter()
        subprocess.run(cmd, env=env, check=True, capture_output=True, text=True)
        if k:
            best = min(best, time.perf_counter() - t0)
    return best


def process_times(reps: int = 3) -> dict[str, float | str]:
    """Wall time of a warm ``rocket-env fly --plot none`` process and of a Python process making
    CartPole-v1 (its reference: the same interpreter start-up and gymnasium import), best of
    ``reps`` after one warm-up each; both in :func:`child_env`."""
    env = child_env()
    cmd, shown = fly_command()
    fly = _process_s(cmd, reps, env)
    cart = _process_s([sys.executable, "-c", _CARTPOLE_PROCESS], reps, env)
    return {"fly_process_s": fly, "cartpole_process_s": cart, "fly_over_cartpole_process": fly / cart,
            "fly_command": shown, "process_repetitions": float(reps)}


# --- memory: a large rollout in bounded chunks -------------------------------------------------------

_ROLLOUT_MEMORY = (
    "import json, resource, sys, time\n"
    "from rocket_env.envs.registration import ENV_KWARGS\n"
    "from rocket_env.envs.rollout import rollout\n"
    "from rocket_env.envs.task import make_task\n"
    "from rocket_env.flight_computer.controllers import SeedPID\n"
    "task = make_task(**ENV_KWARGS['TVCHold-v0'])\n"
    "pid = SeedPID.for_rocket(task.rocket)\n"
    "rollout(task, pid, range(64), logs=False)\n"
    "before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss\n"
    "t0 = time.perf_counter()\n"
    "ro = rollout(task, pid, range(int(sys.argv[1])), logs=False)\n"
    "wall = time.perf_counter() - t0\n"
    "print(json.dumps({'wall_s': wall, 'steps': int(ro.steps.sum()), 'failures': int(ro.failed.sum()),\n"
    "                  'peak_rss_kib': resource.getrusage(resource.RUSAGE_SELF).ru_maxrss,\n"
    "                  'rss_before_kib': before}))\n"
)


def rollout_memory(episodes: int = 100_000) -> dict[str, float]:
    """Peak memory and speed of one :func:`~rocket_env.envs.rollout.rollout` of ``episodes``
    TVCHold-v0 episodes with the seed PID (compiled closed loop, ``logs=False``: the per-episode
    figures only), in a fresh process; the rollout flies them in chunks of ``ROLLOUT_CHUNK_ROWS``,
    so the peak should not grow with the episode count."""
    from rocket_env.envs.rollout import ROLLOUT_CHUNK_ROWS

    out = subprocess.run([sys.executable, "-c", _ROLLOUT_MEMORY, str(int(episodes))], env=child_env(), check=True,
                         capture_output=True, text=True)
    r = json.loads(out.stdout.strip().splitlines()[-1])
    return {"rollout_episodes": float(episodes), "rollout_chunk_rows": float(ROLLOUT_CHUNK_ROWS),
            "rollout_wall_s": r["wall_s"], "rollout_env_steps_per_s": r["steps"] / r["wall_s"],
            "rollout_episodes_per_s": episodes / r["wall_s"], "rollout_failures": float(r["failures"]),
            "rollout_peak_rss_mib": r["peak_rss_kib"] / 1024.0,
            "rollout_rss_before_mib": r["rss_before_kib"] / 1024.0}


def format_memory(res: dict, figures: dict | None = None) -> str:
    return "\n".join([
        f"rollout memory ({int(res['rollout_episodes']):,} TVCHold-v0 episodes, seed PID, compiled closed loop, "
        f"no logs, chunks of {int(res['rollout_chunk_rows'])})",
        f"  wall time {res['rollout_wall_s']:.1f} s: {res['rollout_episodes_per_s']:,.0f} episodes/s, "
        f"{res['rollout_env_steps_per_s']:,.0f} env-steps/s",
        f"  peak RSS {res['rollout_peak_rss_mib']:,.0f} MiB (after the warm-up "
        f"{res['rollout_rss_before_mib']:,.0f} MiB; target <= 2,048 MiB)",
    ])


# --- the flat figures and the targets ---------------------------------------------------------------

FIGURE_KEYS = (
    "simulate_substeps_per_s", "objective_env_steps_per_s", "vector_env_steps_per_s", "sb3_env_steps_per_s",
    "single_substeps_per_s", "batch_substeps_per_s", "cartpole_steps_per_s", "physics_substeps_per_env_step",
    "cold_start_s", "warm_start_s", "fly_process_s", "cartpole_process_s",
)

# (name, numerator figure, denominator figure or None, multiply the numerator by substeps per env step, op, target)
TARGETS = (
    ("simulate / single rocket substeps", "simulate_substeps_per_s", "single_substeps_per_s", False, ">=", 0.6),
    ("objective / vector env steps", "objective_env_steps_per_s", "vector_env_steps_per_s", False, ">=", 1.0),
    ("vector env x substeps / batch substeps", "vector_env_steps_per_s", "batch_substeps_per_s", True, ">=", 0.9),
    ("SB3 / vector env steps", "sb3_env_steps_per_s", "vector_env_steps_per_s", False, ">=", 0.95),
    ("cold start (s)", "cold_start_s", None, False, "<=", 5.0),
    ("fly process / CartPole process", "fly_process_s", "cartpole_process_s", False, "<=", 3.0),
)


def figures_of(sections: dict) -> dict:
    """The flat figures from the nested sections (``physics``, ``env``, ``tuner``, ``processes``; any
    may be missing): one key per figure, None where a figure was not measured (``--quick`` or
    ``--no-startup`` skip the start-up timing)."""
    phys, env = sections.get("physics", {}), sections.get("env", {})
    tuner, proc = sections.get("tuner", {}), sections.get("processes", {})
    out: dict = {}
    if phys:
        out.update(simulate_substeps_per_s=phys["simulate_substeps_per_s"],
                   single_substeps_per_s=phys["single_substeps_per_s"],
                   batch_substeps_per_s=phys["batch_substeps_per_s"],
                   cold_start_s=phys.get("first_compile_startup_s"), warm_start_s=phys.get("cached_startup_s"))
    if env:
        out.update(vector_env_steps_per_s=env["vector_env_steps_per_s"],
                   sb3_env_steps_per_s=env["sb3_vec_env_steps_per_s"], cartpole_steps_per_s=env["cartpole_steps_per_s"],
                   physics_substeps_per_env_step=env["physics_substeps_per_env_step"])
    if tuner:
        out["objective_env_steps_per_s"] = tuner["tuner_env_steps_per_s"]
    if proc:
        out.update(fly_process_s=proc["fly_process_s"], cartpole_process_s=proc["cartpole_process_s"])
    return {k: out[k] for k in FIGURE_KEYS if k in out}


def targets_of(figures: dict) -> list[dict]:
    """The speed targets whose figures this run has, each ``{name, value, op, target, met}``; value and
    met are None where a figure was skipped."""
    rows = []
    for name, num, den, per_step, op, target in TARGETS:
        if num not in figures or (den is not None and den not in figures) or (
                per_step and "physics_substeps_per_env_step" not in figures):
            continue
        a, b = figures[num], (figures[den] if den else 1.0)
        if a is None or b is None:
            rows.append({"name": name, "value": None, "op": op, "target": target, "met": None})
            continue
        value = a * (figures["physics_substeps_per_env_step"] if per_step else 1.0) / b
        met = value >= target if op == ">=" else value <= target
        rows.append({"name": name, "value": value, "op": op, "target": target, "met": bool(met)})
    return rows


def floors_met(sections: dict) -> bool:
    """Whether the measured figures reach their floors (FLOOR_*; the 2-core reference machine)."""
    phys, env = sections.get("physics", {}), sections.get("env", {})
    ok = True
    if phys:
        ok &= phys["single_substeps_per_s"] >= FLOOR_SINGLE and phys["batch_substeps_per_s"] >= FLOOR_BATCH
    if env:
        ok &= env["scalar_steps_per_s"] >= FLOOR_SCALAR_ENV and env["vector_env_steps_per_s"] >= FLOOR_VECTOR_ENV
    return bool(ok)


def run_perf(what: str = "all", quick: bool = False, batch: int = 1024, startup: bool = True) -> dict:
    """One ``rocket-env perf`` run: ``what`` is ``all`` (nested sections physics, env, tuner,
    processes), ``physics`` or ``env`` (that section's keys at the top level, as before). Adds the
    flat ``figures`` (FIGURE_KEYS, the 1-minute load average at the start and the end, the core
    count), the ``targets`` this run can check and ``floors_met``."""
    if what not in ("all", "physics", "env", "memory"):
        raise ValueError(f"perf what = {what!r}; allowed: all, physics, env, memory")
    load0 = os.getloadavg()[0]
    sections: dict
    if what == "memory":
        res: dict = rollout_memory(episodes=10_000 if quick else 100_000)
        sections = {}
    elif what == "all":
        res = perf_all(quick=quick, batch=batch, startup=startup)
        sections = res
    elif what == "physics":
        res = physics_benchmark(batch=batch, quick=quick, startup=startup)
        sections = {"physics": res}
    else:
        res = env_benchmark(num_envs=batch, quick=quick)
        sections = {"env": res}
    figures = figures_of(sections)
    figures["load_average"] = [load0, os.getloadavg()[0]]
    figures["cpu_count"] = os.cpu_count() or 1
    out: dict = dict(res)
    out.update(figures=figures, targets=targets_of(figures), floors_met=floors_met(sections))
    return out


def format_targets(res: dict) -> str:
    """The targets block: each ratio beside its target, met / NOT MET, and one line on the load
    when something is missed on a busy machine (:func:`machine_busy`)."""
    if not res["targets"]:
        return ""
    lines = ["targets (ratios of figures of this run)"]
    for t in res["targets"]:
        if t["value"] is None:
            lines.append(f"  {t['name']:<40s}: not measured ({t['op']} {t['target']:g}; skipped by --quick or "
                         "--no-startup)")
        else:
            lines.append(f"  {t['name']:<40s}: {t['value']:8.3f}   ({t['op']} {t['target']:g})  "
                         + ("met" if t["met"] else "NOT MET"))
    fig = res["figures"]
    missed = not res["floors_met"] or any(t["met"] is False for t in res["targets"])
    if missed and machine_busy(fig):
        lines.append(f"  {load_text(fig)}: the load likely explains what is missed; rerun on an idle machine")
    return "\n".join(lines)


def format_perf(what: str, res: dict) -> str:
    """The text of one :func:`run_perf` result."""
    fig = res.get("figures")
    body = {"all": format_all, "physics": format_physics, "env": format_env, "memory": format_memory}[what](res, fig)
    targets = format_targets(res)
    text = body + ("\n\n" + targets if targets else "")
    return text + ("\n\n" + machine_line(fig) if fig and "load_average" in fig else "")


def machine_line(figures: dict) -> str:
    """``machine: 2 cores, load average (1 min) 0.52 at the start, 0.70 at the end``, with a note
    when :func:`machine_busy`."""
    (start, end), cores = figures["load_average"], figures.get("cpu_count") or 1
    busy = " (busy: figures may be low)" if machine_busy(figures) else ""
    return f"machine: {cores} cores, load average (1 min) {start:.2f} at the start, {end:.2f} at the end{busy}"
