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


@pytest.mark.parametrize("robot", ["agile_eye", "delta"])
def test_randomized_robots_are_in_the_info_every_step_new_each_episode_and_seeded(robot):
    def run():
        env = AgileEyeBatchEnv(num_envs=2, seed=0, robot=robot, randomize=True, episode_steps=5)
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
    plain = AgileEyeBatchEnv(num_envs=2, seed=0, robot=robot, episode_steps=5)
    plain.reset(seed=3)
    assert "robot" not in plain.step(np.zeros((2, 3, 1)))[-1]


@pytest.mark.parametrize(
    ("robot", "preset", "ranges"),
    [
        ("delta", "payload", {"payload_mass": [1.0, 1.0]}),
        ("delta", "delay", {"actuation_delay": [1, 1]}),
        ("agile_eye", "delay", {"actuation_delay": [1, 1]}),
    ],
)
def test_a_randomization_of_one_value_is_that_model_error_bit_for_bit(robot, preset, ranges):
    # The randomized robot is the batch's robot with the draw applied: ranges that can draw
    # only the preset's values simulate the preset's robot, step for step.
    def run(**error):
        env = AgileEyeBatchEnv(num_envs=2, seed=0, robot=robot, episode_steps=40, **error)
        env.reset(seed=4)
        states = []
        for k in range(40):
            env.step(np.full((2, 3, 1), 0.3 * np.sin(0.2 * k)))
            states.append(env.sim.theta.copy())
        return np.array(states)

    randomized, preset_run, nominal = run(randomize=ranges), run(perturb=preset), run()
    np.testing.assert_array_equal(randomized, preset_run)
    assert np.abs(randomized - nominal).max() > 1e-4  # the error changed the motion


def test_the_delta_randomizes_its_own_payload_range():
    from masac.robots import make_batch

    sim = make_batch("delta", num_envs=64, seed=0, randomize="default")
    assert sim.randomized and sim.randomization_presets == ["default"]
    drawn = sim.perturbations
    # a picked object of 0 to 1.2 kg (the Agile Eye's lens: 0 to 0.12 kg), up to 2 cm off
    assert 1.0 < drawn["payload_mass"].max() <= 1.2 and drawn["payload_mass"].min() < 0.2
    assert np.abs(drawn["payload_offset_z"]).max() <= 0.02
    assert set(np.unique(drawn["actuation_delay"])) == {0.0, 1.0}
    assert not make_batch("delta", num_envs=1, seed=0).randomized
    with pytest.raises(InvalidValueError, match='^randomize: unknown preset "wide"; expected one of'):
        make_batch("delta", randomize="wide")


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


@pytest.mark.parametrize("robot", ["agile_eye", "delta"])
def test_bad_perturbations_name_the_argument(robot):
    with pytest.raises(InvalidValueError, match="perturb"):
        AgileEyeBatchEnv(num_envs=1, robot=robot, perturb="heavy")
    with pytest.raises(InvalidValueError, match="randomize.torque_constant_scale"):
        AgileEyeBatchEnv(num_envs=1, robot=robot, randomize={"torque_constant_scale": [1.2, 0.8]})
    with pytest.raises(InvalidValueError, match="^randomize: unknown field `link_mass`"):
        AgileEyeBatchEnv(num_envs=1, robot=robot, randomize={"link_mass": [0.8, 1.2]})
