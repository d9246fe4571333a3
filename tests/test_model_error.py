"""Model error and domain randomization through the environments."""

import numpy as np
import pytest
from masac import task
from masac.envs import AgileEyeBatchEnv
from masac.errors import InvalidValueError


def test_encoder_noise_reaches_observations_but_not_rewards():
    env = AgileEyeBatchEnv(num_envs=3, seed=0, perturb="noise")
    obs = env.reset(seed=1)
    obs, rewards, *_, info = env.step(np.zeros((3, 3, 1)))
    seen = obs[:, :, 0]
    assert 1e-4 < np.abs(seen - env.sim.theta).max() < 1e-2
    np.testing.assert_array_equal(seen, env.sim.measured_theta)
    shown = info["parts"]["ref"][:, :, 1]
    expected = task.reward(env.sim.theta.reshape(-1, 1), shown.reshape(-1, 1), "l1", 1.0).reshape(3, 3)
    np.testing.assert_allclose(rewards, expected)


def test_the_nominal_robot_observes_its_true_state():
    env = AgileEyeBatchEnv(num_envs=2, seed=0)
    obs = env.reset(seed=1)
    np.testing.assert_array_equal(obs[:, :, 0], env.sim.theta)


def test_randomized_robots_are_in_the_info_every_step_new_each_episode_and_seeded():
    def run():
        env = AgileEyeBatchEnv(num_envs=2, seed=0, randomize=True, episode_steps=5)
        env.reset(seed=3)
        draws = []
        for _ in range(12):
            *_, info = env.step(np.zeros((2, 3, 1)))
            assert set(info["robot"]) >= {"payload_mass", "link_mass_scale", "actuation_delay"}
            assert all(v.dtype.kind == "f" and v.shape == (2,) for v in info["robot"].values())
            draws.append(info["robot"]["link_mass_scale"].copy())
        return np.array(draws)

    a, b = run(), run()
    np.testing.assert_array_equal(a, b)
    assert len(np.unique(a[:, 0])) == 3  # three episodes of robot 0, three robots
    assert ((a >= 0.7) & (a <= 1.3)).all()
    plain = AgileEyeBatchEnv(num_envs=2, seed=0, episode_steps=5)
    plain.reset(seed=3)
    assert "robot" not in plain.step(np.zeros((2, 3, 1)))[-1]


def test_a_model_saved_with_a_perturbed_env_carries_it():
    env = AgileEyeBatchEnv(num_envs=1, seed=0, perturb="payload", randomize={"link_mass_scale": [0.9, 1.1]})
    again = AgileEyeBatchEnv.from_spec_dict(env.spec_dict())
    assert again.sim.robot_toml == env.sim.robot_toml
    assert again.randomized


@pytest.mark.parametrize("robot", ["agile_eye", "delta"])
@pytest.mark.parametrize(
    ("perturb", "named"),
    [
        ({"payload_mass": -1.0}, "perturb.payload_mass: must be finite and >= 0"),
        ({"link_mass_scale": 0.0}, "perturb.link_mass_scale: must be finite and > 0"),
        ({"actuation_delay": 20}, "perturb.actuation_delay: must be at most 10"),
        ({"payload_offset": [0.0, 0.0, float("nan")]}, "perturb.payload_offset: must be finite"),
    ],
)
def test_an_out_of_range_model_error_names_the_field_of_perturb_on_every_robot(robot, perturb, named):
    # One model-error type and one check for every robot: the message names the argument the
    # user passed, `perturb`, never an internal name.
    with pytest.raises(InvalidValueError) as caught:
        AgileEyeBatchEnv(num_envs=1, robot=robot, perturb=perturb)
    assert str(caught.value).startswith(named)


def test_bad_perturbations_name_the_argument():
    with pytest.raises(InvalidValueError, match="perturb"):
        AgileEyeBatchEnv(num_envs=1, perturb="heavy")
    with pytest.raises(InvalidValueError, match="randomize.torque_constant_scale"):
        AgileEyeBatchEnv(num_envs=1, randomize={"torque_constant_scale": [1.2, 0.8]})
