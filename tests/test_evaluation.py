"""The statistics of the seed summaries: Student-t p-values and paired comparisons by seed."""

from __future__ import annotations

import math

import numpy as np
import pytest
from masac.evaluation import SeedSummary, paired_comparisons, student_t_p_two_sided


@pytest.mark.parametrize("t", [0.0, 0.3, 1.165, 3.9555, 11.96, 40.0])
def test_t_p_values_match_the_closed_forms_for_one_and_two_degrees_of_freedom(t):
    assert student_t_p_two_sided(t, 1) == pytest.approx(1 - 2 / math.pi * math.atan(t), abs=1e-13)
    assert student_t_p_two_sided(t, 2) == pytest.approx(1 - t / math.sqrt(t * t + 2), abs=1e-13)


def test_t_p_values_at_tabulated_quantiles():
    # t_{0.975} for 4 and 30 degrees of freedom, and the normal limit
    assert student_t_p_two_sided(2.776445, 4) == pytest.approx(0.05, abs=1e-6)
    assert student_t_p_two_sided(2.042272, 30) == pytest.approx(0.05, abs=1e-6)
    assert student_t_p_two_sided(1.959964, 10**7) == pytest.approx(0.05, abs=1e-6)
    assert student_t_p_two_sided(-2.776445, 4) == pytest.approx(0.05, abs=1e-6)


def summary(name, seeds, sums):
    sums = np.asarray(sums, float)
    return SeedSummary(name, list(seeds), sums, np.repeat(sums[:, None] / 3, 3, axis=1))


def test_paired_comparisons_pair_by_seed_and_skip_baselines():
    a = summary("A", [0, 1, 2, 3], [0.020, 0.018, 0.025, 0.030])
    b = summary("B", [3, 0, 1, 2], [0.031, 0.026, 0.029, 0.024])  # other order, same seeds
    c = summary("C", [0, 9], [0.05, 0.06])  # one seed in common with A, B
    pid = summary("PID", [None], [0.029])
    comps = paired_comparisons([a, b, c, pid])
    assert [(x.a, x.b) for x in comps] == [("A", "B")]
    ab = comps[0]
    d = np.array([0.026 - 0.020, 0.029 - 0.018, 0.024 - 0.025, 0.031 - 0.030])
    np.testing.assert_allclose(ab.diffs, d)
    assert ab.row()["a_better_on"] == 3
    t = d.mean() / (d.std(ddof=1) / 2)
    assert ab.t == pytest.approx(t)
    assert ab.p == pytest.approx(student_t_p_two_sided(t, 3))
    assert 0 < ab.p < 1


def test_identical_learners_give_no_evidence_and_constant_gaps_give_certainty():
    same = paired_comparisons(
        [summary("A", [0, 1, 2], [0.02, 0.03, 0.04]), summary("B", [0, 1, 2], [0.02, 0.03, 0.04])]
    )[0]
    assert same.t == 0.0 and same.p == 1.0
    gap = paired_comparisons([summary("A", [0, 1], [0.25, 0.5]), summary("B", [0, 1], [0.5, 0.75])])[
        0
    ]  # exact in binary
    assert gap.t == math.inf and gap.p == 0.0


# ---------------------------------------------------------------------------------------------
# the evaluation scenario
# ---------------------------------------------------------------------------------------------
def test_a_scenario_puts_its_settings_on_top_of_the_controllers():
    from masac.envs import AgileEyeBatchEnv
    from masac.evaluation import Scenario

    trained = AgileEyeBatchEnv(2, observation="paper", control_mode="velocity", bed=False, episode_steps=50)
    env = Scenario(episodes=3, bed=True, episode_steps=70).env(trained.spec_dict())
    assert (env.num_envs, env.autoreset, env.episode_steps) == (3, False, 70)
    s = env.spec_dict()
    assert (s["observation"], s["control_mode"], s["bed"]) == ("paper", "velocity", True)
    # the robot file's episode length when the scenario names none
    assert Scenario().env(trained.spec_dict()).episode_steps == AgileEyeBatchEnv(1).episode_steps


@pytest.mark.parametrize("robot", ["agile_eye", "delta"])
def test_a_scenario_runs_the_nominal_robot_for_a_controller_trained_randomized(robot):
    # the scenario kept the training's randomization: a randomized learner met new robots where
    # the baselines beside it ran the nominal one
    from masac.envs import RobotBatchEnv
    from masac.evaluation import Scenario, evaluate
    from masac.training import make_controller

    trained = RobotBatchEnv(1, robot=robot, randomize="default", seed=0).spec_dict()
    plain = RobotBatchEnv(1, robot=robot, seed=0).spec_dict()
    scenario = Scenario(episodes=3, episode_steps=60)
    env, nominal = scenario.env(trained), scenario.env(plain)
    assert not env.randomized
    assert all((v == v[0]).all() for v in env.sim.perturbations.values())
    # the same episodes, bit for bit, as the nominal robot's
    runs = [evaluate(make_controller("pd-gravity", e), e, seed=scenario.seed).rmse for e in (env, nominal)]
    np.testing.assert_array_equal(*runs)


def test_fewer_episodes_are_the_first_of_the_standard_ones():
    """A run's periodic evaluation (training.eval_episodes = 4, eval_seed 2024) and
    ``--episodes 4`` run the first 4 of the standard scenario's 8 episodes, episode by episode."""
    from masac.evaluation import Scenario, evaluate
    from masac.training import env_for, make_controller
    from masac.workflow.config import TrainingSettings

    t = TrainingSettings()
    assert (t.eval_episodes, t.eval_seed) == (4, Scenario().seed)
    rmse = {}
    for n in (t.eval_episodes, Scenario().episodes):
        scenario = Scenario(episodes=n, episode_steps=100)
        env = scenario.env(env_for("pd-gravity", 1).spec_dict())
        rmse[n] = evaluate(make_controller("pd-gravity", env), env, seed=scenario.seed).rmse
    assert np.array_equal(rmse[4], rmse[8][:4]) and not np.array_equal(rmse[8][:4], rmse[8][4:])


def test_settings_of_another_version_and_bad_scenarios_are_clear_errors():
    from masac import errors
    from masac.evaluation import Scenario

    with pytest.raises(errors.ConfigError, match="gravity_scale"):
        Scenario().env({"agents": "single", "gravity_scale": 2.0})
    for field, value in [("episodes", 0), ("seed", -1), ("episode_steps", 0), ("episodes", 1.5)]:
        with pytest.raises(errors.InvalidValueError, match=field):
            Scenario(**{field: value})
