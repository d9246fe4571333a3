"""With domain randomization, the drawn robots reach the run's logs."""

import csv

import pytest
from masac.agents import MASAC
from masac.envs import AgileEyeBatchEnv
from masac.workflow.logging import RunLogger


@pytest.mark.parametrize("robot", ["agile_eye", "delta"])
def test_randomized_robots_are_logged_at_every_log_entry(tmp_path, robot):
    env = AgileEyeBatchEnv(num_envs=2, seed=0, robot=robot, randomize="default", episode_steps=30)
    model = MASAC(env, seed=0, hidden=(8, 8), learning_starts=60, batch_size=16, buffer_size=1000)
    log = RunLogger(tmp_path, "masac", tensorboard=True)
    model.learn(120, log_interval=40, callback=lambda m: log.entries(m))
    log.close()
    rows = list(csv.DictReader((tmp_path / "robots.csv").open()))
    assert [float(r["timesteps"]) for r in rows] == [40, 80, 120]
    scales = [float(r["link_mass_scale"]) for r in rows]
    assert all(0.7 <= s <= 1.3 for s in scales) and len(set(scales)) > 1  # new robots each episode
    assert list((tmp_path / "tensorboard").iterdir())
    plain = AgileEyeBatchEnv(num_envs=2, seed=0, robot=robot, episode_steps=30)
    other = RunLogger(tmp_path / "plain", "masac", tensorboard=False)
    quiet = MASAC(plain, seed=0, hidden=(8, 8), learning_starts=60, batch_size=16, buffer_size=1000)
    quiet.learn(80, log_interval=40, callback=lambda m: other.entries(m))
    assert not (tmp_path / "plain" / "robots.csv").exists()
