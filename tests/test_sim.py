"""masac.sim.AgileEyeSim: the Python API of the simulator. The physics itself is
tested in Rust (crates/agile_eye_sim/tests); here: shapes, semantics, determinism, errors."""

from __future__ import annotations

import numpy as np
import pytest
from masac import errors
from masac import kinematics as kin
from masac.sim import AgileEyeSim, default_robot_toml, load_robot


def pd(sim, target, kp=3.0, kd=0.1):
    return kp * (target - sim.theta) - kd * sim.thetadot


def test_construction_and_shapes():
    sim = AgileEyeSim(num_envs=3, seed=1)
    assert sim.num_envs == 3
    assert sim.control_mode == "torque" and sim.bed
    assert sim.physics_dt == pytest.approx(1e-3) and sim.control_period == pytest.approx(1e-2)
    for name, shape in [
        ("theta", (3, 3)),
        ("thetadot", (3, 3)),
        ("platform_R", (3, 3, 3)),
        ("bed_euler", (3, 3)),
        ("bed_rates", (3, 3)),
        ("theta_ref", (3, 3)),
        ("theta_ref_clean", (3, 3)),
        ("theta_ref_next", (3, 3)),
        ("time", (3,)),
        ("closure_error", (3,)),
        ("failed", (3,)),
        ("s_d", (3, 6)),
    ]:
        assert getattr(sim, name).shape == shape, name
    assert sim.failed.dtype == bool
    assert sim.limits["torque_limit"] == 1.0 and sim.episode_steps == 2000
    obs = sim.step(np.zeros((3, 3)))
    assert set(obs) == {"theta", "thetadot", "s_d", "theta_ref_next"}
    np.testing.assert_allclose(sim.time, 0.01)
    # Outputs are fresh arrays.
    a = sim.theta
    a[:] = 99
    assert not np.allclose(sim.theta, 99)


def test_reset_starts_at_the_clean_reference_and_platform_is_fk():
    sim = AgileEyeSim(num_envs=4, seed=2)
    np.testing.assert_allclose(sim.theta, sim.theta_ref_clean, atol=1e-12)
    np.testing.assert_array_equal(sim.thetadot, 0.0)
    np.testing.assert_allclose(sim.platform_R, kin.fk(sim.theta), atol=1e-12)
    # The IK noise has the file's standard deviation and is fixed per instant.
    win = sim.reference_window(range(0, 200))
    clean = sim.reference_window(range(0, 200), clean=True)
    noise = win - clean
    assert 0.0015 < noise.std() < 0.0025
    np.testing.assert_array_equal(sim.reference_window([1]), win[:, 1:2])
    np.testing.assert_array_equal(sim.theta_ref_next, win[:, 1])
    # The clean reference is IK of the camera-frame reference (bounded by its amplitudes).
    assert np.all(np.abs(clean) < 1.3)


def test_a_negative_offset_reads_the_past_and_a_bad_offset_is_named():
    sim = AgileEyeSim(num_envs=2, seed=4)
    first = sim.reference_window([0])
    np.testing.assert_array_equal(sim.reference_window([-7, 0]), np.concatenate([first, first], axis=1))
    shown = [sim.reference_window([0])]
    for _ in range(3):
        sim.step(np.zeros((2, 3)))
        shown.append(sim.reference_window([0]))
    np.testing.assert_array_equal(sim.reference_window([-3, -2, -1, 0]), np.concatenate(shown, axis=1))
    np.testing.assert_array_equal(
        sim.reference_window([-3], clean=True),
        AgileEyeSim(num_envs=2, seed=4).reference_window([0], clean=True),
    )
    for bad in ([0.5], ["1"], [2**63]):
        with pytest.raises(errors.InvalidValueError, match="offsets"):
            sim.reference_window(bad)


def test_given_state_is_consistent():
    sim = AgileEyeSim(num_envs=2, bed=False, seed=3)
    th = np.array([[0.1, -0.2, 0.3], [0.0, 0.4, -0.1]])
    thd = np.array([[1.0, 0.0, -1.0], [0.5, 0.5, 0.5]])
    sim.reset(theta=th, thetadot=thd)
    np.testing.assert_allclose(sim.theta, th, atol=1e-12)
    np.testing.assert_allclose(sim.thetadot, thd, atol=1e-12)
    np.testing.assert_allclose(sim.platform_R, kin.fk(th), atol=1e-12)
    assert np.all(sim.closure_error < 1e-12)
    # A subset.
    sim.reset(theta=[[0.2, 0.2, 0.2]], env_ids=[1])
    np.testing.assert_allclose(sim.theta[1], 0.2, atol=1e-12)
    np.testing.assert_allclose(sim.theta[0], th[0], atol=1e-12)


def test_closure_and_fk_over_a_long_run():
    sim = AgileEyeSim(num_envs=2, seed=4)
    rng = np.random.default_rng(0)
    target = sim.theta.copy()
    worst = 0.0
    for _k in range(500):
        sim.step(pd(sim, target) + rng.uniform(-0.3, 0.3, (2, 3)))
        worst = max(worst, float(sim.closure_error.max()))
    assert not sim.failed.any()
    assert worst < 1e-5
    assert float(sim.max_drift.max()) < 1e-2
    R_fk = kin.fk(sim.theta, sim.platform_R)
    ang = np.arccos(
        np.clip((np.trace(np.swapaxes(R_fk, 1, 2) @ sim.platform_R, axis1=1, axis2=2) - 1) / 2, -1, 1)
    )
    assert ang.max() < 1e-5


def test_rollout_matches_step_and_shapes():
    cmds = np.random.default_rng(1).uniform(-0.1, 0.1, (25, 3, 3))
    a = AgileEyeSim(num_envs=3, seed=5)
    b = AgileEyeSim(num_envs=3, seed=5, num_threads=2)
    th, thd = b.rollout(cmds)
    assert th.shape == thd.shape == (25, 3, 3)
    for k in range(25):
        a.step(cmds[k])
        np.testing.assert_array_equal(a.theta, th[k])
        np.testing.assert_array_equal(a.thetadot, thd[k])


def test_determinism_across_seeds_and_batch_sizes():
    def run(n, threads=1):
        sim = AgileEyeSim(num_envs=n, seed=11, num_threads=threads)
        target = sim.theta.copy()
        noise = np.random.default_rng(2).uniform(-0.2, 0.2, (40, 3))
        out = []
        for k in range(40):
            sim.step(pd(sim, target) + noise[k])
            out.append(np.concatenate([sim.theta[0], sim.bed_euler[0], sim.theta_ref_next[0]]))
        return np.array(out)

    a, b, c = run(1), run(1), run(64, threads=2)
    assert a.tobytes() == b.tobytes()
    assert a.tobytes() == c.tobytes()
    # Per-env seeds: an env's episode depends on its own seed only.
    s1 = AgileEyeSim(num_envs=3, seed=0)
    s1.reset(seed=[7, 8, 9])
    s2 = AgileEyeSim(num_envs=1, seed=123)
    s2.reset(seed=[8])
    np.testing.assert_array_equal(s1.reference_window([0, 5])[1], s2.reference_window([0, 5])[0])


def test_velocity_mode_tracks_a_speed():
    sim = AgileEyeSim(num_envs=1, control_mode="velocity", bed=False, reference=False, seed=0)
    cmd = np.array([[0.5, -0.3, 0.2]])
    for _ in range(20):
        sim.step(cmd)
    # Steady state: thetadot = omega_cmd - tau_load / gain; tau_load is mostly gravity, < 0.1 N*m.
    assert np.abs(sim.thetadot - cmd).max() < 0.1 / sim.limits["velocity_servo_gain"]
    assert np.all(np.sign(sim.thetadot) == np.sign(cmd))


def test_bed_moves_a_held_robot_only_when_on():
    spreads = {}
    for bed in (False, True):
        sim = AgileEyeSim(num_envs=1, control_mode="velocity", bed=bed, seed=3)
        th0 = sim.theta.copy()
        hist = []
        for k in range(150):
            sim.step(30.0 * (th0 - sim.theta))
            if k >= 50:
                hist.append(sim.theta[0].copy())
        spreads[bed] = np.ptp(np.array(hist), axis=0).max()
        if not bed:
            np.testing.assert_array_equal(sim.bed_euler, 0.0)
        else:
            assert np.abs(sim.bed_euler).max() > 0 and np.abs(sim.bed_euler).max() <= 0.2
    assert spreads[False] < 1e-7 and spreads[True] > 1e-3


def test_user_reference_euler_and_matrices():
    T = 50
    t = np.arange(T) * 0.01
    euler = np.stack([0.1 * np.sin(t), 0.2 * np.cos(t), -0.1 * t], axis=1)
    a = AgileEyeSim(num_envs=2, reference=euler, seed=0)
    b = AgileEyeSim(num_envs=2, reference=kin.camera_euler_to_R(euler), seed=0)
    expected = kin.ik(kin.camera_euler_to_R(euler))
    np.testing.assert_allclose(a.reference_window(range(T), clean=True)[0], expected, atol=1e-12)
    np.testing.assert_allclose(b.reference_window(range(T), clean=True)[1], expected, atol=1e-12)
    np.testing.assert_allclose(a.theta[0], expected[0], atol=1e-12)
    # Beyond the end, the last sample is held.
    np.testing.assert_allclose(a.reference_window([T + 10], clean=True)[0, 0], expected[-1], atol=1e-12)
    # One trajectory per env, and a reset with a new one.
    per_env = np.stack([euler, -euler], axis=1)
    c = AgileEyeSim(num_envs=2, reference=per_env, seed=0)
    np.testing.assert_allclose(c.theta_ref_clean[1], kin.ik(kin.camera_euler_to_R(-euler[0])), atol=1e-12)
    c.reset(env_ids=[0], reference=-euler)
    np.testing.assert_allclose(c.theta_ref_clean[0], c.theta_ref_clean[1], atol=1e-12)


def test_failures_freeze_and_never_return_nan():
    sim = AgileEyeSim(num_envs=2, bed=False, seed=0, closure_threshold=1e-3)
    for _ in range(300):
        sim.step(np.zeros((2, 3)))  # no torque: the top-heavy robot falls
        for x in (sim.theta, sim.thetadot, sim.platform_R):
            assert np.isfinite(x).all()
    assert sim.beyond_position_limit.any()
    assert sim.failed.any()
    i = int(np.flatnonzero(sim.failed)[0])
    assert sim.failure_reason[i] != ""
    assert sim.truncated[i]
    frozen = sim.theta[i].copy()
    sim.step(np.zeros((2, 3)))
    np.testing.assert_array_equal(sim.theta[i], frozen)
    sim.reset(env_ids=[i])
    assert not sim.failed[i] and sim.failure_reason[i] == ""


@pytest.mark.parametrize(
    "bad, exc",
    [
        (np.zeros((2, 3)), errors.ShapeError),
        (np.zeros((3,)), errors.ShapeError),
        ([[0, 0, float("nan")]] * 3, errors.NonFiniteError),
        ([[0, 0, float("inf")]] * 3, errors.NonFiniteError),
        ([["a", "b", "c"]] * 3, errors.DTypeError),
    ],
)
def test_bad_commands(bad, exc):
    sim = AgileEyeSim(num_envs=3, seed=0)
    before = sim.theta
    with pytest.raises(exc):
        sim.step(bad)
    np.testing.assert_array_equal(sim.theta, before)
    np.testing.assert_array_equal(sim.time, 0.0)
    with pytest.raises(errors.ShapeError):
        sim.rollout(np.zeros((5, 2, 3)))
    with pytest.raises(errors.NonFiniteError):
        sim.rollout(np.full((5, 3, 3), np.nan))


def test_bad_options():
    with pytest.raises(errors.InvalidValueError):
        AgileEyeSim(control_mode="position")
    with pytest.raises(errors.InvalidValueError):
        AgileEyeSim(num_envs=0)
    with pytest.raises(errors.InvalidValueError):
        AgileEyeSim(physics_dt=1e-3, control_period=0.0105)
    with pytest.raises(errors.InvalidValueError):
        AgileEyeSim(reference="sometimes")
    with pytest.raises(errors.ShapeError):
        AgileEyeSim(num_envs=2, reference=np.zeros((10, 4)))
    sim = AgileEyeSim(num_envs=2, seed=0)
    with pytest.raises(errors.ShapeError):
        sim.reset(theta=np.zeros((3, 3)))
    with pytest.raises(errors.NonFiniteError):
        sim.reset(theta=[[np.nan, 0, 0]] * 2)
    with pytest.raises(errors.InvalidValueError):
        sim.reset(env_ids=[2])
    with pytest.raises(errors.ShapeError):
        sim.reset(seed=[1, 2, 3])
    with pytest.raises(errors.NotARotationError):
        AgileEyeSim(reference=np.ones((5, 3, 3)))


def test_robot_file_errors_name_the_key(tmp_path):
    text = default_robot_toml()
    missing = text.replace("distal_mass = 0.060", "")
    with pytest.raises(errors.ConfigError, match="inertia.distal_mass"):
        AgileEyeSim(robot=missing)
    unknown = text.replace("gravity = 9.81", "gravity = 9.81\ngravvity = 1.0")
    p = tmp_path / "robot.toml"
    p.write_text(unknown)
    with pytest.raises(errors.ConfigError, match="simulation.gravvity"):
        AgileEyeSim(robot=p)
    with pytest.raises(errors.ConfigError, match="actuators.torque_limit"):
        AgileEyeSim(robot=text.replace("torque_limit = 1.0", "torque_limit = -1.0"))
    with pytest.raises(errors.MasacIOError):
        AgileEyeSim(robot=tmp_path / "nope.toml")
    # A dict robot (e.g. modified values) works, and round-trips.
    d = load_robot()
    d["actuators"]["torque_limit"] = 0.5
    sim = AgileEyeSim(robot=d, seed=0)
    assert sim.limits["torque_limit"] == 0.5
    sim.step(np.full((1, 3), 5.0))  # clipped to 0.5 N*m, fine


def test_energy_without_damping_and_gravity():
    d = load_robot()
    d["actuators"]["motor_damping"] = 0.0
    d["actuators"]["passive_damping"] = 0.0
    d["simulation"]["gravity"] = 0.0
    sim = AgileEyeSim(robot=d, bed=False, seed=0)
    sim.reset(theta=[[0.1, -0.2, 0.15]], thetadot=[[1.5, -1.0, 2.0]])
    e0 = float(sim.kinetic_energy[0])
    _ = sim.rollout(np.zeros((100, 1, 3)))
    assert abs(float(sim.kinetic_energy[0]) - e0) / e0 < 0.02


def test_bed_dynamics_match_mujoco():
    """The bed's inertial loads against an independent implementation: MuJoCo with the bed as
    three prescribed hinges about the pivot (benchmarks/mujoco_agile_eye.py), the same bed signal
    and the same closed-loop torque law, 1 s. Differences come from the two first-order
    integrators at 1 ms (~3e-4 rad on a fixed base, benchmarks); a missing or wrong inertial term
    shows as the bed's effect itself (compared against a run with the bed frozen)."""
    pytest.importorskip("mujoco")
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    mja = pytest.importorskip("mujoco_agile_eye")

    sim = AgileEyeSim(num_envs=1, bed=True, reference=False, seed=21)
    th0 = np.array([0.2, -0.1, 0.3])
    sim.reset(theta=th0[None])
    steps = 100

    def law(th, thd):
        return np.clip(3.0 * (th0 - th) - 0.1 * thd, -1, 1)

    ours = []
    for _k in range(steps):
        sim.step(law(sim.theta[0], sim.thetadot[0])[None])
        ours.append(sim.theta[0].copy())
    ours = np.array(ours)
    bed = sim.bed_signal(0, np.arange(steps * 10) * 1e-3)

    def mujoco_run(frozen: bool):
        mj = mja.AgileEyeMujoco(bed=True)
        b0 = bed[0]
        mj.reset(theta=th0, bed_rpy=b0[:3], bed_rates=np.zeros(3) if frozen else b0[3:6])
        out = []
        for k in range(steps):
            traj = bed[10 * k : 10 * k + 10].copy()
            if frozen:
                traj[:] = np.r_[b0[:3], np.zeros(6)]
            mj.step(law(mj.theta, mj.thetadot), n=10, bed_traj=traj)
            out.append(mj.theta.copy())
        return np.array(out)

    moving, frozen = mujoco_run(False), mujoco_run(True)
    diff = np.abs(ours - moving).max()
    effect = np.abs(moving - frozen).max()
    assert effect > 1e-3, effect  # the bed matters in this run
    assert diff < 0.1 * effect, (diff, effect)
    print(f"bed run: rapier vs MuJoCo {diff:.2e} rad, bed effect {effect:.2e} rad")
    assert diff < 1e-3, diff
