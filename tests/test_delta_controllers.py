"""The joint-space baselines of masac.robots.controllers on the Delta (and, through the same
code, the Agile Eye): the order the results table reports (computed torque ahead of PD +
gravity, PD + gravity at least as good as the torque PID) measured on a few short episodes,
the payload preset's effect on PD + gravity, determinism, the reference fit's derivatives,
and bad arguments as typed errors naming the argument."""

from __future__ import annotations

import numpy as np
import pytest
from masac.errors import InvalidValueError
from masac.robots import make_batch
from masac.robots.controllers import (
    ComputedTorque,
    PDGravity,
    TorquePID,
    VelocityPID,
    _ReferenceFit,
    run_episodes,
)

# A few short episodes on a seed neither the tuning (0, 1) nor the evaluation (2024) uses.
SEED, EPISODES, STEPS = 7, 2, 300


def test_computed_torque_beats_pd_gravity_which_is_no_worse_than_the_torque_pid():
    ct = run_episodes("delta", ComputedTorque(), EPISODES, SEED, steps=STEPS)
    pd = run_episodes("delta", PDGravity(), EPISODES, SEED, steps=STEPS)
    pid = run_episodes("delta", TorquePID(), EPISODES, SEED, steps=STEPS)
    for r in (ct, pd, pid):
        assert not r.failed.any(), r.failure_reasons
        assert r.per_motor_rmse.shape == (EPISODES, 3) and np.isfinite(r.per_motor_rmse).all()
        assert np.allclose(r.rmse_sum, r.per_motor_rmse.sum(axis=1))
    assert ct.mean_rmse_sum < 0.8 * pd.mean_rmse_sum, (ct.mean_rmse_sum, pd.mean_rmse_sum)
    assert pd.mean_rmse_sum <= pid.mean_rmse_sum, (pd.mean_rmse_sum, pid.mean_rmse_sum)
    # The platform's error follows the motors' (mm, the Delta's poses are in metres).
    assert ct.pose_rmse_mm.mean() < pd.pose_rmse_mm.mean()
    assert 0.1 < ct.pose_rmse_mm.mean() < 5.0


def test_the_payload_preset_worsens_pd_gravity():
    nominal = run_episodes("delta", PDGravity(), EPISODES, SEED, steps=STEPS)
    payload = run_episodes("delta", PDGravity(), EPISODES, SEED, perturb="payload", steps=STEPS)
    assert (payload.rmse_sum > nominal.rmse_sum).all(), (payload.rmse_sum, nominal.rmse_sum)
    assert (payload.pose_rmse > nominal.pose_rmse).all()
    # The 1 kg the nominal gravity compensation does not know pulls the platform down.
    sims = {}
    for preset in ("nominal", "payload"):
        sim = make_batch("delta", reference="home", seed=SEED, perturb=preset)
        ctrl = PDGravity(clean_reference=True)
        ctrl.reset(sim)
        for _ in range(100):
            sim.step(ctrl.command(sim))
        sims[preset] = sim.pose[0, 2] - sim.reference_pose[0, 2]
    assert abs(sims["nominal"]) < 1e-6 and sims["payload"] < -1e-5, sims


def test_episodes_are_deterministic_and_the_velocity_pid_drives_in_velocity_mode():
    a = run_episodes("delta", VelocityPID(), EPISODES, SEED, perturb="all", steps=100)
    b = run_episodes("delta", VelocityPID(), EPISODES, SEED, perturb="all", steps=100)
    c = run_episodes("delta", VelocityPID(), EPISODES, SEED + 1, perturb="all", steps=100)
    assert np.array_equal(a.per_motor_rmse, b.per_motor_rmse) and np.array_equal(a.pose_rmse, b.pose_rmse)
    assert not np.array_equal(a.per_motor_rmse, c.per_motor_rmse)
    assert a.steps == 100 and not a.failed.any()
    # Without the speed feedforward the PI lags the reference more.
    pi = run_episodes("delta", VelocityPID(feedforward=False), EPISODES, SEED, steps=STEPS)
    ff = run_episodes("delta", VelocityPID(), EPISODES, SEED, steps=STEPS)
    assert ff.mean_rmse_sum < pi.mean_rmse_sum


def test_the_same_controllers_drive_the_agile_eye():
    r = run_episodes("agile_eye", PDGravity(kp=20.0, kd=0.22), 2, SEED, steps=100)
    assert r.pose_unit == "rad" and not r.failed.any() and np.isfinite(r.rmse_sum).all()
    assert r.per_motor_rmse.shape == (2, 3)
    with pytest.raises(InvalidValueError, match="pose_unit"):
        _ = r.pose_rmse_mm


def test_on_the_agile_eyes_moving_bed_the_model_based_controllers_compensate_it():
    # The bed tilts gravity and swings the base (the generic model takes it, bed=); ignoring it
    # leaves computed torque far behind, and on a base at rest the option changes nothing.
    def rmse(controller, bed):
        return run_episodes("agile_eye", controller, 2, SEED, steps=300, bed=bed).mean_rmse_sum

    compensated = rmse(ComputedTorque(3600.0, 120.0, 20), True)
    ignored = rmse(ComputedTorque(3600.0, 120.0, 20, compensate_bed=False), True)
    assert compensated < 0.5 * ignored
    still = rmse(ComputedTorque(3600.0, 120.0, 20), False)
    assert still == rmse(ComputedTorque(3600.0, 120.0, 20, compensate_bed=False), False)
    assert rmse(PDGravity(20.0, 0.22), True) < rmse(PDGravity(20.0, 0.22, compensate_bed=False), True)


class _QuadraticReference:
    """A stand-in robot whose motor references are r(t) = c0 + c1 t + c2 t^2 (no noise)."""

    control_period = 0.01

    def __init__(self, k: np.ndarray):
        self.k = np.asarray(k)
        self.c = np.array([[0.1, -0.2, 0.3], [1.0, 0.5, -2.0], [3.0, -1.0, 0.7]])  # rows c0, c1, c2

    @property
    def time(self):
        return self.k * self.control_period

    def r(self, t):
        return self.c[0] + self.c[1] * t[..., None] + self.c[2] * t[..., None] ** 2

    def reference_window(self, offsets, clean=False):
        # Before the episode's start the first reference is repeated, as the sim does.
        kk = np.maximum(self.k[:, None] + np.asarray(offsets)[None, :], 0)
        return self.r(kk * self.control_period)


@pytest.mark.parametrize("window, preview", [(3, 2), (10, 2), (3, 10), (30, 10)])
def test_the_reference_fit_recovers_a_quadratic_reference_and_its_derivatives(window, preview):
    robot = _QuadraticReference(k=[0, 1, 50])  # at the start (few samples) and later
    pos, vel, acc = _ReferenceFit(window, robot.control_period, 0.0, preview)(robot, clean=True)
    t = robot.time
    assert np.allclose(pos, robot.r(t), atol=1e-9)
    assert np.allclose(vel, robot.c[1] + 2 * robot.c[2] * t[:, None], atol=1e-7)
    assert np.allclose(acc, np.broadcast_to(2 * robot.c[2], acc.shape), atol=1e-5)
    # Window 3 is the plain finite difference of the three newest samples (t_k .. t_{k+2}).
    if (window, preview) == (3, 2):
        s = robot.reference_window([0, 1, 2])
        dt = robot.control_period
        assert np.allclose(vel, (-3 * s[:, 0] + 4 * s[:, 1] - s[:, 2]) / (2 * dt))
        assert np.allclose(acc, (s[:, 0] - 2 * s[:, 1] + s[:, 2]) / dt**2)


def test_a_fit_reading_the_preview_reads_the_samples_ahead():
    """With ``preview=10`` the fit reads up to t_{k+10}; its samples are the newest ones."""
    robot = _QuadraticReference(k=[40])
    fit = _ReferenceFit(30, robot.control_period, 0.0, 10)
    assert fit.offsets == list(range(-19, 11))
    # A reference whose last sample alone moves: only a fit that reads it sees it.
    bumped = _QuadraticReference(k=[40])
    plain = bumped.reference_window
    bumped.reference_window = lambda offsets, clean=False: (
        plain(offsets) + (np.asarray(offsets) == 10)[None, :, None]
    )
    assert not np.allclose(fit(bumped, True)[0], fit(robot, True)[0])
    assert np.allclose(
        _ReferenceFit(30, 0.01, 0.0)(bumped, True)[0], _ReferenceFit(30, 0.01, 0.0)(robot, True)[0]
    )


def test_computed_torque_on_the_preview_tracks_closer_and_says_so_in_its_name():
    """Reading the 10 samples ahead, the fit's position at t_k no longer lags the reference:
    computed torque tracks the Delta closer than on the samples up to t_{k+2}."""
    plain = ComputedTorque(window=30)
    ahead = ComputedTorque(window=30, preview=10)
    assert "preview" not in plain.name and ahead.name.endswith(", preview=10)")
    a = run_episodes("delta", plain, EPISODES, SEED, steps=STEPS)
    b = run_episodes("delta", ahead, EPISODES, SEED, steps=STEPS)
    assert not (a.failed.any() or b.failed.any())
    assert (b.rmse_sum < 0.85 * a.rmse_sum).all(), (b.rmse_sum, a.rmse_sum)
    # The velocity PID's feedforward and PD + gravity's fit take the preview too.
    assert VelocityPID(window=20, preview=10).name.endswith("window=20, preview=10)")
    assert PDGravity(window=20, preview=10).name.endswith("window=20, preview=10)")


def test_a_reset_restarts_the_integrators_of_the_envs_named():
    sim = make_batch("delta", num_envs=2, seed=SEED)
    pid = TorquePID()
    pid.reset(sim)
    for _ in range(5):
        sim.step(pid.command(sim))
    assert (pid.integral != 0).all()
    pid.reset(sim, env_ids=[1])
    assert (pid.integral[0] != 0).all() and (pid.integral[1] == 0).all()


def test_bad_arguments_are_typed_errors_naming_the_argument():
    for make, arg in [
        (lambda: TorquePID(kp=-1.0), "kp"),
        (lambda: TorquePID(ki=float("nan")), "ki"),
        (lambda: PDGravity(kd="fast"), "kd"),
        (lambda: PDGravity(window=2), "window"),
        (lambda: ComputedTorque(window=None), "window"),
        (lambda: ComputedTorque(kp=True), "kp"),
        (lambda: VelocityPID(feedforward="yes"), "feedforward"),
        (lambda: VelocityPID(integral_limit=-0.1), "integral_limit"),
        (lambda: PDGravity(clean_reference=1), "clean_reference"),
        (lambda: ComputedTorque(compensate_bed="yes"), "compensate_bed"),
        (lambda: ComputedTorque(preview=11), "preview"),
        (lambda: ComputedTorque(preview=1), "preview"),
        (lambda: ComputedTorque(preview=True), "preview"),
        (lambda: ComputedTorque(preview=10.0), "preview"),
        (lambda: PDGravity(preview=10), "preview"),
        (lambda: VelocityPID(feedforward=False, preview=10), "preview"),
    ]:
        with pytest.raises(InvalidValueError, match=f"^{arg}: "):
            make()
    with pytest.raises(InvalidValueError, match="^controller: "):
        run_episodes("delta", "pid", 1, 0, steps=1)
    with pytest.raises(InvalidValueError, match="^episodes: "):
        run_episodes("delta", PDGravity(), 0, 0, steps=1)
    with pytest.raises(InvalidValueError, match="^steps: "):
        run_episodes("delta", PDGravity(), 1, 0, steps=1.5)
    with pytest.raises(InvalidValueError, match="^seed: "):
        run_episodes("delta", PDGravity(), 1, "2024", steps=1)
    with pytest.raises(InvalidValueError, match="reference"):
        run_episodes("delta", PDGravity(), 1, 0, reference="square", steps=1)
    with pytest.raises(InvalidValueError, match="perturb"):
        run_episodes("delta", PDGravity(), 1, 0, perturb="heavy", steps=1)
    torque_sim = make_batch("delta", seed=0)
    with pytest.raises(InvalidValueError, match="^robot: VelocityPID runs in velocity mode"):
        VelocityPID().reset(torque_sim)
    with pytest.raises(InvalidValueError, match="^robot: expected a masac.robots.RobotSim"):
        PDGravity().reset(object())
    pd = PDGravity()
    pd.reset(torque_sim)
    with pytest.raises(InvalidValueError, match="^robot: PDGravity is bound to another robot"):
        pd.command(make_batch("delta", seed=0))
    with pytest.raises(InvalidValueError, match="^env_ids: "):
        pd.reset(torque_sim, env_ids=[3])


def test_a_long_reference_fit_lags_the_adept_cycle_noise_or_not():
    """The Adept cycle's strokes last a few control periods: computed torque with the random
    task's 20-sample fit lags them on the noise-free setpoints too, and plain finite
    differences (window 3) follow them."""
    steps = 100  # two cycles of 0.5 s
    mm = {
        (w, clean): run_episodes(
            "delta", ComputedTorque(window=w, clean_reference=clean), 1, 2024, reference="adept", steps=steps
        ).pose_rmse_mm[0]
        for w, clean in [(20, True), (3, True), (3, False)]
    }
    assert mm[(20, True)] > 10 * mm[(3, True)], mm
    assert mm[(3, True)] < 1.0 and mm[(3, False)] < 0.5 * mm[(20, True)], mm
