"""Killed jobs resume: a tune cut mid-write (a partial last line of ``evaluations.jsonl``, a
killed process, a broken ``search.json``) resumes, again and again, with the history of an
uninterrupted search; a finished search extends to a larger budget; ``tune --out`` never reuses a
search without ``--resume``; a train run killed while writing a policy folder resumes."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from experiments.cli import main
from rocket_env.envs.scenarios import scenario_path
from tuners.search import Checkpoint, bayes_search, grid_search

TINY = str(scenario_path("tiny"))
BOUNDS = [(0.5, 50.0), (0.05, 5.0)]
NAMES = ("kp", "kd")
META = {"what": "a linear bowl"}
REPO = Path(__file__).resolve().parents[1]


def bowl(x: np.ndarray) -> dict[str, np.ndarray]:
    """A smooth cost in log space with its minimum inside the bounds."""
    u = np.log(np.atleast_2d(x))
    return {"cost": (u[:, 0] - 1.0) ** 2 + 3.0 * (u[:, 1] + 1.5) ** 2 + 0.1}


class Killed(Exception):
    pass


class Flights:
    """The cost, counting flown candidates; raises Killed on its ``kill_at``-th call."""

    def __init__(self, kill_at: int | None = None):
        self.calls, self.flown, self.kill_at = 0, 0, kill_at

    def __call__(self, x: np.ndarray) -> dict[str, np.ndarray]:
        self.calls += 1
        if self.kill_at is not None and self.calls >= self.kill_at:
            raise Killed
        self.flown += np.atleast_2d(x).shape[0]
        return bowl(x)


def grid(evaluate, folder, budget=60):
    return grid_search(evaluate, BOUNDS, budget, NAMES, folder=folder, progress=False, meta=META)


def cut_last_line(path: Path) -> int:
    """Cut the file in the middle of its last line, as a kill mid-append does; the bytes cut."""
    data = path.read_bytes()
    start = data.rstrip(b"\n").rfind(b"\n") + 1
    keep = start + (len(data) - start) // 2
    path.write_bytes(data[:keep])
    return len(data) - keep


def records(path: Path) -> list[dict]:
    text = path.read_text()
    assert text.endswith("\n")
    return [json.loads(line) for line in text.splitlines()]  # every line whole: nothing glued


def test_a_search_cut_mid_write_resumes_twice_and_ends_as_an_uncut_one(tmp_path, capsys):
    whole = grid(Flights(), tmp_path / "whole")
    folder = tmp_path / "cut"
    with pytest.raises(Killed):
        grid(Flights(kill_at=3), folder)
    n_before = len(records(folder / "evaluations.jsonl"))
    cut_last_line(folder / "evaluations.jsonl")  # the kill landed mid-append
    # first resume: the partial line is cut off (one line on stderr), then it is killed again
    again = Flights(kill_at=3)
    with pytest.raises(Killed):
        grid(again, folder)
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "evaluations.jsonl: cut off a partial last line" in err
    lines = records(folder / "evaluations.jsonl")
    assert len(lines) == n_before - 1 + again.flown
    cut_last_line(folder / "evaluations.jsonl")
    # second resume after a second cut: it finishes
    last = Flights()
    resumed = grid(last, folder)
    assert "partial last line" in capsys.readouterr().err
    assert resumed.x == whole.x and resumed.cost == whole.cost
    assert len(records(folder / "evaluations.jsonl")) == whole.n  # the cut candidates flown again, once
    done = Flights()
    grid(done, folder)
    assert done.flown == 0 and capsys.readouterr().err == ""


def test_a_whole_last_record_without_its_newline_is_kept(tmp_path, capsys):
    grid(Flights(), tmp_path, budget=9)
    path = tmp_path / "evaluations.jsonl"
    path.write_bytes(path.read_bytes()[:-1])
    again = Flights()
    grid(again, tmp_path, budget=9)
    assert again.flown == 0 and "newline" in capsys.readouterr().err
    assert len(records(path)) == 9


def test_a_broken_line_before_the_last_and_a_broken_search_json_name_their_file(tmp_path):
    grid(Flights(), tmp_path, budget=9)
    path = tmp_path / "evaluations.jsonl"
    lines = path.read_text().splitlines(keepends=True)
    path.write_text("".join(lines[:3] + ['{"x": [1.0, \n'] + lines[3:]))
    with pytest.raises(ValueError, match=r"evaluations.jsonl:4: not a checkpoint record"):
        grid(Flights(), tmp_path, budget=9)
    for bad in ('{"x": [1.0], "cost": 1.0}\n', '{"x": [1e999, 1.0, 1.0], "cost": NaN}\n', '{"cost": 1.0}\n'):
        path.write_text("".join(lines[:3] + [bad] + lines[3:]))  # parseable, but not a record of this search
        with pytest.raises(ValueError, match=r"evaluations.jsonl:4: not a checkpoint record"):
            grid(Flights(), tmp_path, budget=9)
    meta = tmp_path / "search.json"
    meta.write_text(meta.read_text()[:7])
    with pytest.raises(ValueError, match=r"search.json: not readable JSON \(JSONDecodeError") as exc:
        Checkpoint(tmp_path, META, 9)
    assert "\n" not in str(exc.value)


def test_search_json_is_written_atomically(tmp_path):
    grid(Flights(), tmp_path, budget=9)
    assert json.loads((tmp_path / "search.json").read_text()) == {**META, "budget": 9}
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []  # no temp file left


KILLED_RUN = """
import os, signal, sys
import numpy as np
from tuners.search import grid_search
calls = 0
def cost(x):
    global calls
    calls += 1
    if calls == 4:
        os.kill(os.getpid(), signal.SIGKILL)
    u = np.log(np.atleast_2d(x))
    return {"cost": (u[:, 0] - 1.0) ** 2 + 3.0 * (u[:, 1] + 1.5) ** 2 + 0.1}
grid_search(cost, [(0.5, 50.0), (0.05, 5.0)], 60, ("kp", "kd"), folder=sys.argv[1], progress=False,
            meta={"what": "a linear bowl"})
"""


def test_a_search_killed_by_sigkill_then_cut_resumes(tmp_path):
    folder = tmp_path / "killed"
    proc = subprocess.run([sys.executable, "-c", textwrap.dedent(KILLED_RUN), str(folder)], cwd=REPO,
                          capture_output=True, timeout=120)
    assert proc.returncode == -signal.SIGKILL
    assert len(records(folder / "evaluations.jsonl")) > 0
    cut_last_line(folder / "evaluations.jsonl")
    resumed = grid(Flights(), folder)
    assert resumed.x == grid(Flights(), tmp_path / "whole").x


def test_a_finished_grid_search_extends_to_a_larger_budget_and_stops_early_on_a_smaller(tmp_path, capsys):
    short = grid(Flights(), tmp_path, budget=20)
    more = Flights()
    longer = grid(more, tmp_path, budget=40)
    assert "extending the search from a budget of 20 to 40 evaluations" in capsys.readouterr().err
    assert longer.n == 40 and more.flown == 20 and longer.x[:20] == short.x and longer.cost[:20] == short.cost
    assert json.loads((tmp_path / "search.json").read_text()) == {**META, "budget": 40, "plan_budget": 20}
    same = Flights()
    assert grid(same, tmp_path, budget=40).x == longer.x and same.flown == 0
    fewer = Flights()
    first = grid(fewer, tmp_path, budget=12)
    assert fewer.flown == 0 and first.x == short.x[:12]
    with pytest.raises(ValueError, match=r"other settings \(what: 'a linear bowl' -> 'another'\)"):
        grid_search(Flights(), BOUNDS, 40, NAMES, folder=tmp_path, progress=False, meta={"what": "another"})


@pytest.mark.slow
def test_a_finished_bayes_search_extends_with_the_same_history(tmp_path):
    def run(evaluate, budget):
        return bayes_search(evaluate, BOUNDS, budget, NAMES, seed=2, q=4, folder=tmp_path, progress=False,
                            meta=META)

    short = run(Flights(), 9)  # 6 Sobol points and a round of 3 (the budget's rest)
    more = Flights()
    longer = run(more, 17)
    assert longer.n == 17 and more.flown == 8  # the round of 3 proposed again whole, then two rounds of 4
    np.testing.assert_array_equal(longer.x[:9], short.x)


def tune_cli(*args: str) -> int:
    return main(["tune", "--method", "grid", "--scenarios", TINY, "--quiet", "--no-plots", *args])


@pytest.mark.slow
def test_cli_tune_refuses_to_reuse_out_resumes_a_cut_and_extends(tmp_path, capsys):
    out = tmp_path / "t"
    assert tune_cli("--budget", "4", "--out", str(out)) == 0
    path = out / "evaluations.jsonl"
    first = path.read_text()
    capsys.readouterr()
    # the same --out again without --resume: refused in one line, nothing touched
    assert tune_cli("--budget", "4", "--out", str(out)) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"--out {out}: holds a search already" in err and f"--resume {out}" in err
    assert path.read_text() == first
    # the same budget: finished
    assert tune_cli("--budget", "4", "--resume", str(out)) == 0
    text = capsys.readouterr().out
    assert "is finished: its 4 evaluations were all in the checkpoint" in text and "(replaced the previous" in text
    # a cut mid-write, then a larger budget: repaired and extended, the first evaluations kept
    cut_last_line(path)
    assert tune_cli("--budget", "6", "--resume", str(out)) == 0
    cap = capsys.readouterr()
    assert "partial last line" in cap.err and "6 evaluations" in cap.out
    recs = records(path)
    assert len(recs) == 6 and [r["x"] for r in recs[:3]] == [json.loads(line)["x"] for line in first.splitlines()[:3]]
    assert json.loads((out / "result.json").read_text())["evaluations"] == 6
    # a broken search.json: one line naming it
    (out / "search.json").write_text("{")
    assert tune_cli("--budget", "6", "--resume", str(out)) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"{out / 'search.json'}: not readable JSON" in err


def test_cli_tune_unknown_parameter_is_one_line_naming_it_and_the_allowed(tmp_path, capsys):
    assert tune_cli("--tune", "kp,kx", "--budget", "2", "--out", str(tmp_path / "t")) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "'kx'" in err and "allowed" in err
    for name in ("kp", "ki", "kd", "k_damping"):
        assert name in err.split("allowed")[1]


# --- train: a kill while a policy folder is written ------------------------------------------------


def _policy(folder: Path, steps: int) -> None:
    folder.mkdir(parents=True)
    (folder / "policy.json").write_text(json.dumps({"num_timesteps": steps}))


def test_half_written_policy_folders_left_by_a_kill_are_not_resumed_from(tmp_path):
    from agents.run_dir import checkpoint_dir, latest_policy_dir

    run = tmp_path / "run"
    _policy(checkpoint_dir(run, 1024), 1024)
    # killed while writing the 2048-step checkpoint and the final policy: their temp folders remain,
    # one with a cut policy.json, one without
    tmp_ckpt = run / "checkpoints" / f".tmp_step_0000002048_{os.getpid() + 1}"
    tmp_ckpt.mkdir()
    (tmp_ckpt / "actor.pt").write_bytes(b"\x80\x02half")
    (tmp_ckpt / "policy.json").write_text('{"num_timesteps": 20')
    (run / f".tmp_run_{os.getpid() + 1}").mkdir()
    (run / f".tmp_run_{os.getpid() + 1}" / "actor.pt").write_bytes(b"half")
    # and between the two renames of a checkpoint replaced in place: its older copy under .old_*
    _policy(run / "checkpoints" / f".old_step_0000003072_{os.getpid() + 1}", 3072)
    assert latest_policy_dir(run) == checkpoint_dir(run, 1024)


@pytest.mark.slow
def test_train_resumes_past_the_temp_folders_of_a_killed_write(tmp_path):
    from agents.run_dir import checkpoint_dir, latest_policy_dir
    from agents.train import train

    small = {"run": {"checkpoint_every": 512, "eval_every": 0, "n_envs": 4},
             "algo": {"n_steps": 128, "batch_size": 256, "n_epochs": 1}, "policy": {"net_arch": [8]}}
    run = tmp_path / "run"
    train("ppo", "RocketEnv/TVCHold-v0", timesteps=1024, seed=1, config=small, out=run, progress=False)
    for name in ("policy.json", "actor.pt", "training.pt", "training.json"):  # killed before the final policy
        (run / name).unlink()
    tmp = run / "checkpoints" / ".tmp_step_0000001536_1"
    tmp.mkdir()
    (tmp / "policy.json").write_text('{"num_times')
    (run / ".tmp_run_1").mkdir()
    assert latest_policy_dir(run) == checkpoint_dir(run, 512)
    res = train(resume=run, timesteps=1536, progress=False)
    assert res.num_timesteps == 1536 and latest_policy_dir(run) == run
    assert json.loads((run / "policy.json").read_text())["num_timesteps"] == 1536


def test_cli_tune_refuses_a_used_out_and_names_a_broken_search_json(tmp_path, capsys):
    out = tmp_path / "t"
    out.mkdir()
    (out / "evaluations.jsonl").write_text("")
    assert tune_cli("--budget", "2", "--out", str(out)) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "holds a search already (evaluations.jsonl)" in err and "--resume" in err
    (out / "search.json").write_text('{"rocket": "TVC')
    assert tune_cli("--budget", "2", "--resume", str(out)) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"{out / 'search.json'}: not readable JSON" in err
