"""A saved model carries its environment: ``masac evaluate`` and ``masac render`` run each model
in the env settings it was trained in (observation mode, agents, control mode, ...), with the
evaluation scenario's seed, episodes and bed on top, through the console script."""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from masac.agents import MASAC, SAC
from masac.envs import AgileEyeBatchEnv
from masac.evaluation import evaluate

MASAC_CLI = str(Path(sys.executable).with_name("masac"))
TINY = dict(hidden=(16, 16), learning_starts=100, batch_size=32, buffer_size=1000, seed=0)


def masac(*args, cwd=None):
    return subprocess.run([MASAC_CLI, *map(str, args)], capture_output=True, text=True, timeout=600, cwd=cwd)


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    """Two tiny models of non-default env settings: a multi-agent one in the ``paper``
    observation mode (8 inputs per agent, not 10) and a single-agent one in velocity mode
    trained without the bed (the observation size of a default SAC, so only its settings tell
    them apart)."""
    root = tmp_path_factory.mktemp("models")
    paper = MASAC(AgileEyeBatchEnv(2, observation="paper", episode_steps=50, seed=0), **TINY)
    paper.learn(300, progress_bar=False)
    single = SAC(
        AgileEyeBatchEnv(2, agents="single", control_mode="velocity", bed=False, episode_steps=50, seed=0),
        **TINY,
    )
    single.learn(300, progress_bar=False)
    return {"paper": paper.save(root / "paper.pt"), "single": single.save(root / "single.pt")}


# the settings each model was trained in, written out here rather than read from the file
TRAINED_IN = {
    "paper": dict(agents="per_limb", observation="paper"),
    "single": dict(agents="single", control_mode="velocity"),
}


def expected_sum(path, episodes: int, seed: int, **settings) -> float:
    """The RMSE sum of a model evaluated through the Python API in the given env (the
    scenario's bed on, the robot file's episode length)."""
    env = AgileEyeBatchEnv(episodes, autoreset=False, **settings)
    return evaluate(MASAC.load(path, env=env, buffer=False), env, seed=seed).rmse_sum


def test_evaluate_runs_each_model_in_its_own_env(models, tmp_path):
    run = masac(
        "evaluate",
        models["paper"],
        models["single"],
        "--episodes",
        2,
        "--eval-seed",
        5,
        "--no-baselines",
        "--out",
        tmp_path,
    )
    assert run.returncode == 0, run.stderr
    rows = list(csv.DictReader(open(tmp_path / "rmse.csv")))
    assert [r["controller"] for r in rows] == ["MASAC (torque)", "SAC (velocity)"]
    for row, kind in zip(rows, ["paper", "single"], strict=True):
        want = expected_sum(models[kind], 2, 5, **TRAINED_IN[kind])
        assert float(row["sum"]) == want, kind
    # the single-agent model in a default (torque) env would have scored otherwise
    assert float(rows[1]["sum"]) != expected_sum(models["single"], 2, 5, agents="single")


def test_the_scenario_bed_applies_on_top_of_the_models_settings(models, tmp_path):
    run = masac(
        "evaluate", models["single"], "--episodes", 1, "--no-bed", "--no-baselines", "--out", tmp_path
    )
    assert run.returncode == 0, run.stderr
    (row,) = csv.DictReader(open(tmp_path / "rmse.csv"))
    assert float(row["sum"]) == expected_sum(models["single"], 1, 2024, bed=False, **TRAINED_IN["single"])


@pytest.mark.parametrize("kind", ["paper", "single"])
def test_render_runs_the_model_in_its_own_env(models, tmp_path, kind):
    out = tmp_path / f"{kind}.gif"
    run = masac("render", models[kind], "--seconds", 0.3, "--out", out)
    assert run.returncode == 0, run.stderr
    assert out.stat().st_size > 1000


def test_a_model_whose_env_cannot_be_built_here_is_one_clear_error(models, tmp_path):
    """A file whose env settings this version does not know (say, from a newer masac)."""
    state = torch.load(models["paper"], weights_only=True)
    state["env"]["gravity_scale"] = 2.0
    path = tmp_path / "newer.pt"
    torch.save(state, path)
    for cmd in (["evaluate", path, "--no-baselines", "--out", tmp_path], ["render", path]):
        run = masac(*cmd, cwd=tmp_path)
        assert run.returncode == 2, run.stderr
        lines = run.stderr.strip().splitlines()
        assert len(lines) == 1, run.stderr
        assert "newer.pt" in lines[0] and "gravity_scale" in lines[0]


def test_the_baselines_are_evaluated_under_their_own_names(tmp_path):
    from masac.training import BASELINE_LABELS, BASELINES

    run = masac("evaluate", "--episodes", 1, "--out", tmp_path)
    assert run.returncode == 0, run.stderr
    rows = list(csv.DictReader(open(tmp_path / "rmse.csv")))
    assert [r["controller"] for r in rows] == [BASELINE_LABELS[b] for b in BASELINES]
