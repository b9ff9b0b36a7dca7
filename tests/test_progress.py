"""The progress display: a bar updated in place on a terminal, bounded plain lines elsewhere."""

from __future__ import annotations

import io
import re

import pytest

from rocket_env.progress import Progress, is_terminal


class FakeTerminal(io.StringIO):
    def isatty(self) -> bool:
        return True


PCT = re.compile(r"(\d+) %")


def test_log_output_has_no_carriage_return_and_few_lines():
    s = io.StringIO()
    bar = Progress(1000, "tune grid", stream=s)
    assert not bar.tty
    for k in range(1, 1001):
        bar.update(k, f"best {1.0 / k:.3g}")
    bar.close()
    text = s.getvalue()
    assert "\r" not in text
    lines = text.splitlines()
    assert 10 <= len(lines) <= 11  # one per 10 % (the 100 % line is the final one) and the final line
    assert lines[-1].startswith("tune grid |####################| 1000/1000 100 %")
    assert "best 0.001" in lines[-1]
    pcts = [int(PCT.search(line).group(1)) for line in lines]
    assert pcts == sorted(pcts) and max(pcts) == 100


def test_log_lines_heartbeat_when_slow(monkeypatch):
    clock = iter(float(t) for t in range(0, 10_000, 30))  # 30 s between calls
    monkeypatch.setattr("rocket_env.progress.time.perf_counter", lambda: next(clock))
    s = io.StringIO()
    bar = Progress(1000, "slow", stream=s, heartbeat_s=60.0)
    for k in range(1, 11):  # 1 % in 300 s: no percent step, a line every minute
        bar.update(k)
    lines = s.getvalue().splitlines()
    assert 4 <= len(lines) <= 6


def test_terminal_bar_updates_in_place(monkeypatch):
    clock = iter(float(t) for t in range(10_000))  # 1 s between calls: every update redraws
    monkeypatch.setattr("rocket_env.progress.time.perf_counter", lambda: next(clock))
    s = FakeTerminal()
    bar = Progress(5, "tune bayes", stream=s)
    assert bar.tty
    for k in range(1, 6):
        bar.update(k, "best 0.5")
    bar.close()
    text = s.getvalue()
    assert text.count("\n") == 1 and text.endswith("\n")  # one line, redrawn
    frames = [f for f in text.rstrip("\n").split("\r") if f]
    assert len(frames) >= 5
    assert "5/5 100 %" in frames[-1] and "[" in frames[-1] and "<" in frames[-1]


def test_terminal_shorter_line_blanks_the_longer_one():
    s = FakeTerminal()
    bar = Progress(3, "x", stream=s)
    bar.update(1, "a long postfix here")
    bar.update(3, "b")
    frames = s.getvalue().split("\r")
    assert len(frames[-1]) >= len(frames[-2])


def test_percent_never_exceeds_100():
    s = io.StringIO()
    bar = Progress(100, "train", stream=s, unit="steps")
    for k in (50, 100, 101, 128, 2048):
        bar.update(k)
        assert bar.percent() <= 100.0
    bar.close()
    assert all(int(m) <= 100 for m in PCT.findall(s.getvalue()))
    t = FakeTerminal()
    tb = Progress(100, "train", stream=t)
    tb.update(101)
    tb.close()
    assert "101 %" not in t.getvalue() and "100 %" in t.getvalue()


def test_disabled_and_empty_write_nothing():
    for bar in (Progress(10, "q", enabled=False, stream=io.StringIO()), Progress(0, "e", stream=io.StringIO())):
        bar.update(5)
        bar.write("note")
        bar.close()
        assert bar.stream.getvalue() == ""


def test_close_once_and_context_manager():
    s = io.StringIO()
    with Progress(4, "ctx", stream=s) as bar:
        bar.advance(2)
        bar.write("a note")
        bar.advance(2)
    bar.close()
    lines = s.getvalue().splitlines()
    assert "a note" in lines and lines[-1].startswith("ctx |") and "4/4" in lines[-1]
    assert sum("4/4" in line for line in lines) == 1


def test_is_terminal_without_isatty():
    assert not is_terminal(object())
    assert is_terminal(FakeTerminal())


def test_terminal_line_fits_the_terminal(monkeypatch):
    import os

    monkeypatch.setattr("rocket_env.progress.shutil.get_terminal_size", lambda fallback: os.terminal_size((40, 24)))
    s = FakeTerminal()
    bar = Progress(10, "tune bayes", stream=s)
    bar.update(10, "best 1.8 actuator_weight 77.2 actuator_rate_weight 1e-06 integral_weight 1e+05")
    frames = [f for f in s.getvalue().split("\r") if f]
    assert frames and all(len(f) <= 39 for f in frames) and frames[-1].endswith("...")


def test_training_callback_never_shows_more_than_100_percent(capsys):
    """SB3 rounds a run up to whole rollouts: 128 steps of a 100-step run must read 100 %, not 128 %."""
    from types import SimpleNamespace

    from agents.callbacks import ProgressCallback, progress_callback

    assert isinstance(progress_callback(), ProgressCallback)
    cb = ProgressCallback()
    cb.model = SimpleNamespace(num_timesteps=0)
    cb.locals = {"total_timesteps": 100}
    cb._on_training_start()
    for n in range(8, 129, 8):
        cb.model.num_timesteps = n
        cb._on_step()
    cb._on_training_end()
    err = capsys.readouterr().err
    assert "\r" not in err  # captured stderr is no terminal: plain lines
    pcts = [int(p) for p in PCT.findall(err)]
    assert pcts and max(pcts) == 100 and "128/100" in err.splitlines()[-1]
    assert len(err.splitlines()) <= 21


def test_training_callback_counts_to_where_sb3_stops(capsys):
    """PPO collects whole rollouts: a 100-step run of 2 envs x 32 steps ends at 128, and the bar's
    total says 128, not 100 (a real SB3 run, so the rounding rule is SB3's own)."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env

    from agents.callbacks import ProgressCallback, rounded_total_timesteps

    model = PPO("MlpPolicy", make_vec_env("CartPole-v1", n_envs=2, seed=0), n_steps=32,
                batch_size=32, n_epochs=1, seed=0, device="cpu")
    assert rounded_total_timesteps(model, 100) == 128 and rounded_total_timesteps(model, 128) == 128
    model.learn(100, callback=ProgressCallback())
    assert model.num_timesteps == 128
    last = capsys.readouterr().err.splitlines()[-1]
    assert "128/128" in last and "100%" in last.replace(" ", "")


@pytest.mark.parametrize("train_freq, n_envs, total, stops_at", [
    (4, 1, 10, 12), (3, 2, 10, 12), ((2, "step"), 2, 10, 12), (1, 1, 10, 10), ((1, "episode"), 1, 10, 10)])
def test_rounded_total_of_an_off_policy_run(train_freq, n_envs, total, stops_at):
    """SAC collects ``train_freq`` vector steps per rollout (its ``n_steps`` is the n-step return);
    counted in episodes the end is unknown, and the run's own total is shown."""
    from stable_baselines3 import SAC
    from stable_baselines3.common.env_util import make_vec_env

    from agents.callbacks import rounded_total_timesteps

    model = SAC("MlpPolicy", make_vec_env("Pendulum-v1", n_envs=n_envs, seed=0), train_freq=train_freq,
                learning_starts=1000, buffer_size=1000, seed=0, device="cpu")
    assert rounded_total_timesteps(model, total) == stops_at
    if train_freq != (1, "episode"):  # an episode of Pendulum is 200 steps: SB3 stops at 200
        model.learn(total)
        assert model.num_timesteps == stops_at


def test_rounded_total_of_a_resumed_run():
    from types import SimpleNamespace

    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env

    from agents.callbacks import rounded_total_timesteps

    model = PPO("MlpPolicy", make_vec_env("CartPole-v1", n_envs=4, seed=0), n_steps=16, batch_size=64,
                device="cpu")
    model.num_timesteps = 640  # 10 rollouts of 64 done
    assert rounded_total_timesteps(model, 700) == 704 and rounded_total_timesteps(model, 600) == 600
    assert rounded_total_timesteps(SimpleNamespace(num_timesteps=0, n_steps=16), 10) == 10  # not an SB3 model
