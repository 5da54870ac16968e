"""Every trainer runs end to end on a tiny budget, from the API and the command line."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ground.train_dqn import PRESETS, Config, train

ROOT = Path(__file__).resolve().parents[2]


def _tiny(tmp_path, **kw):
    base = dict(total_timesteps=600, num_envs=4, learning_starts=64, batch_size=16, eval_every=300, eval_episodes=6,
                buffer_size=1000, hidden="16,16", out_dir=str(tmp_path), progress=False, plots=True)
    base.update(kw)
    return Config(**base)


@pytest.mark.parametrize("prioritized,double,algo", [(True, True, "pdqn"), (False, False, "dqn")])
def test_general_grid_trainer_end_to_end(tmp_path, prioritized, double, algo):
    summary = train(_tiny(tmp_path, prioritized=prioritized, double=double))
    run = Path(summary["run_dir"])
    assert summary["algo"] == algo and summary["global_steps"] >= 600 and summary["gradient_steps"] > 0
    for name in ("config.json", "episodes.csv", "evals.csv", "summary.json", "curves.png", "model.pt", "final.pt",
                 "reference_obs.npy"):
        assert (run / name).stat().st_size > 0, name
    assert 0.0 <= summary["final_eval"]["success_rate"] <= 1.0
    assert np.load(run / "reference_obs.npy").shape == (6, 208)


def test_trainer_is_reproducible_for_a_seed(tmp_path):
    a = train(_tiny(tmp_path / "a", total_timesteps=300, eval_every=300))
    b = train(_tiny(tmp_path / "b", total_timesteps=300, eval_every=300))
    assert a["final_eval"] == {**b["final_eval"], "wall_s": a["final_eval"]["wall_s"]}


def test_paper2_preset_runs_by_episodes(tmp_path):
    config = Config(**{**PRESETS["paper2-dqn"], "total_episodes": 30, "eval_every": 15, "learning_starts": 32,
                       "out_dir": str(tmp_path), "progress": False, "plots": False})
    summary = train(config)
    assert summary["episodes"] == 30 and summary["algo"] == "dqn"
    assert "optimal_rate" in summary["final_eval"] or summary["final_eval"]["success_rate"] == 0.0


def test_any_gymnasium_env_by_id(tmp_path):
    summary = train(_tiny(tmp_path, env_id="CartPole-v1", eval_episodes=2, plots=False))
    assert summary["final_eval"]["mean_return"] > 0


def test_command_line_help_and_tiny_run(tmp_path):
    env = {"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"}
    out = subprocess.run([sys.executable, "-m", "ground", "train", "--help"], capture_output=True, text=True, env=env, cwd=ROOT)
    assert out.returncode == 0 and "Double-DQN target" in out.stdout and "paper2-dqn" in out.stdout
    out = subprocess.run([sys.executable, "-m", "ground", "train", "--total-timesteps", "200", "--num-envs", "4",
                          "--learning-starts", "50", "--eval-episodes", "4", "--hidden", "8", "--no-progress",
                          "--no-plots", "--out-dir", str(tmp_path), "--run-name", "cli"],
                         capture_output=True, text=True, env=env, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    summary = json.loads((tmp_path / "cli" / "summary.json").read_text())
    assert summary["command"].startswith("python -m ground train --total-timesteps 200")
    bad = subprocess.run([sys.executable, "-m", "ground", "train", "--hidden", "a,b", "--out-dir", str(tmp_path)],
                         capture_output=True, text=True, env=env, cwd=ROOT)
    assert bad.returncode == 2 and "--hidden must be comma-separated integers" in bad.stderr
