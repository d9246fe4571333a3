"""The Agile Eye's two Python classes of episodes run one native batch (``RobotSimBatch``, the
episode layer ``parallel_robot::batch``): :class:`masac.robots.agile_eye.sim.AgileEyeSim` (its
envs' arrays, the bed) and :class:`masac.robots.RobotSim` (any robot's). With the bed at rest
they give the same episodes bit for bit, both report the position limit with the episode running
on, and the first gives the figures of the native class of its own it had before."""

from __future__ import annotations

import numpy as np
import pytest
from masac.robots import make_batch
from masac.robots.agile_eye.sim import AgileEyeSim


@pytest.mark.parametrize("perturb", [None, "all"])
def test_the_agile_eyes_two_classes_run_the_same_episodes(perturb):
    own = AgileEyeSim(num_envs=2, bed=False, reference=True, seed=7, perturb=perturb)
    generic = make_batch("agile_eye", num_envs=2, reference="random", seed=7, perturb=perturb)
    np.testing.assert_array_equal(own.theta, generic.theta)
    q0 = own.theta.copy()
    for k in range(30):
        np.testing.assert_array_equal(own.theta_ref, generic.reference_window([0])[:, 0])
        command = 2.0 * (q0 + 0.1 * np.sin(0.1 * k) - own.measured_theta) - 0.1 * own.measured_thetadot
        own.step(command)
        generic.step(command)
        np.testing.assert_array_equal(own.theta, generic.theta)
        np.testing.assert_array_equal(own.measured_thetadot, generic.measured_thetadot)
        np.testing.assert_array_equal(own.platform_R, generic.pose)
    assert np.abs(own.theta - q0).max() > 1e-3  # the robots moved


def test_both_classes_report_the_position_limit_and_run_on():
    own = AgileEyeSim(num_envs=1, control_mode="velocity", bed=False, reference=False, seed=0)
    generic = make_batch("agile_eye", num_envs=1, control_mode="velocity", reference="home", seed=0)
    limit = own.limits["position_limit"]
    start = np.array([[limit - 0.03, 0.0, 0.0]])
    for sim in (own, generic):
        sim.reset(theta=start, thetadot=np.zeros((1, 3)))
    for _ in range(6):
        for sim in (own, generic):
            sim.step(np.array([[1.0, 0.0, 0.0]]))
    for sim in (own, generic):
        assert sim.theta[0, 0] > limit
        assert sim.beyond_position_limit.tolist() == [True]
        assert sim.numerical_failure.tolist() == [False]
    np.testing.assert_array_equal(own.theta, generic.theta)


def test_a_reference_window_reaches_one_episode_ahead_at_most():
    # the IK noise of every instant up to the farthest offset is drawn and kept: a window far
    # beyond the episode is refused, naming offsets, rather than drawing noise without end
    from masac.errors import InvalidValueError

    sim = AgileEyeSim(num_envs=1, seed=0)
    steps = sim.episode_steps
    assert sim.reference_window([-steps, steps]).shape == (1, 2, 3)
    with pytest.raises(InvalidValueError, match=rf"offsets: must lie within \+-{steps}"):
        sim.reference_window([steps + 1])


def test_any_robot_with_a_bed_rocks_on_it_through_make_batch():
    # make_batch(bed=True) runs the Agile Eye on its moving bed as AgileEyeSim does, bit for bit
    own = AgileEyeSim(num_envs=2, bed=True, reference=True, seed=4)
    generic = make_batch("agile_eye", num_envs=2, reference="random", seed=4, bed=True)
    assert generic.bed and generic.has_bed
    for _ in range(20):
        command = 0.3 * np.sin(own.theta)
        own.step(command)
        generic.step(command)
    np.testing.assert_array_equal(own.theta, generic.theta)
    np.testing.assert_array_equal(own.bed_euler, generic.bed_angles)
    np.testing.assert_array_equal(own.bed_rates, generic.bed_rates)
    np.testing.assert_array_equal(own.body_poses(), generic.body_poses())
    assert np.abs(generic.bed_angles).max() > 1e-4  # the bed moved
    # without it the base is at rest
    still = make_batch("agile_eye", num_envs=2, reference="random", seed=4)
    assert not still.bed and still.has_bed
    np.testing.assert_array_equal(still.bed_angles, np.zeros((2, 3)))


def test_a_robot_without_a_bed_refuses_one_naming_bed():
    from masac.errors import InvalidValueError

    assert not make_batch("delta", seed=0).has_bed
    with pytest.raises(InvalidValueError, match="bed: the delta has no disturbance bed"):
        make_batch("delta", seed=0, bed=True)
    with pytest.raises(InvalidValueError, match="bed: expected True or False"):
        make_batch("agile_eye", seed=0, bed="yes")


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"physics_dt": -1.0}, "physics_dt: must be finite and > 0, got -1"),
        ({"physics_dt": float("nan")}, "physics_dt: must be finite and > 0"),
        ({"control_period": 0.0105}, r"control_period: must be a whole multiple of physics_dt \(0.001\)"),
    ],
)
def test_timing_overrides_are_checked_as_the_robot_file_naming_the_argument(kwargs, message):
    from masac.errors import InvalidValueError

    with pytest.raises(InvalidValueError, match=message):
        AgileEyeSim(**kwargs)
    sim = AgileEyeSim(physics_dt=0.0005, control_period=0.01, seed=0)  # a valid override takes
    assert sim.physics_dt == 0.0005 and round(sim.control_period / sim.physics_dt) == 20


def test_the_class_on_the_generic_bindings_gives_the_figures_of_its_own_bindings():
    # AgileEyeSim once had a native class of its own (AgileEyeSimBatch); it now wraps the
    # RobotSimBatch every robot runs. These figures are that class's, printed by a build of
    # 01df32a: everything on (the bed, a random reference, the `all` preset, randomization), then
    # Euler-angle references per env in velocity mode with the timing and the solver replaced.
    # Within one machine the two gave the same bits for 335 arrays of such runs; here rel 1e-9.
    rng = np.random.default_rng(3)
    sim = AgileEyeSim(num_envs=2, seed=5, perturb="all", randomize=True)
    for _ in range(40):
        sim.step(rng.normal(0, 0.4, (2, 3)))
    pinned = {
        "theta": [
            [-1.5701932381952906, -3.138649875910862, -1.2131132669509161],
            [-1.569820471513854, -0.008663251727253324, -1.4071646895440117],
        ],
        "bed_euler": [
            [0.014531458732948322, -0.10130174642086683, -0.15719542187152494],
            [0.019937767089239396, -0.09591725632967027, -0.028868912184350157],
        ],
        "theta_ref_next": [
            [-0.2544770475846809, -0.10569583675853104, -0.002595101468212918],
            [-0.4477424159744902, -0.04852472243827092, 0.008930131559165114],
        ],
        "kinetic_energy": [0.01717556421347571, 0.14792176855815828],
    }
    for name, value in pinned.items():
        np.testing.assert_allclose(getattr(sim, name), value, rtol=1e-9, atol=1e-12, err_msg=name)
    t = np.arange(60) * 0.01
    euler = np.stack([0.3 * np.sin(2 * t), 0.2 * np.cos(3 * t), 0.1 * np.sin(5 * t)], axis=1)
    sim = AgileEyeSim(
        num_envs=2,
        control_mode="velocity",
        bed=False,
        reference=np.stack([euler, 0.5 * euler], axis=1),
        seed=11,
        physics_dt=5e-4,
        substeps=2,
        projection=False,
    )
    for _ in range(30):
        sim.step(rng.normal(0, 0.5, (2, 3)))
    pinned = {
        "theta": [
            [-0.07061378984789718, 0.17855594750713563, -0.11001436727185902],
            [-0.04443345875312723, 0.06337663260099877, -0.06440571853538848],
        ],
        "theta_ref_clean": [
            [-0.2100514246864193, 0.0050004724672286695, -0.08499201169674414],
            [-0.10745055297508421, 0.0022569025344281787, -0.040741345952245545],
        ],
    }
    for name, value in pinned.items():
        np.testing.assert_allclose(getattr(sim, name), value, rtol=1e-9, atol=1e-12, err_msg=name)
