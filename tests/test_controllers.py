"""The model-based controllers and their reference filter."""

import numpy as np
import pytest
from masac.agents.pid import TorquePID
from masac.controllers import ComputedTorque, PDGravity, ReferenceFilter
from masac.envs import AgileEyeBatchEnv
from masac.errors import InvalidValueError
from masac.evaluation import evaluate


def test_the_filter_is_exact_on_quadratics_and_averages_noise_away():
    dt, n = 0.01, 2
    f = ReferenceFilter(n, dt, window=20, at=-dt)
    c = np.array([[0.1, -0.2, 0.3], [0.0, 0.5, -0.4]])
    sig = lambda t: 0.2 + c[:, None, 0] * 0 + c * t + 0.5 * c**2 * t * t  # noqa: E731
    for k in range(30):
        pos, vel, acc = f.update(np.stack([sig((k + 1) * dt), sig((k + 2) * dt)], axis=1))
        t = k * dt
        if k >= 2:  # from three samples on the fit is exact
            np.testing.assert_allclose(pos, sig(t), atol=1e-12)
            np.testing.assert_allclose(vel, c + c**2 * t, atol=1e-9)
            np.testing.assert_allclose(acc, c**2, atol=1e-6)
    # on pure noise of std 1 the position estimate's spread is far below 1
    rng = np.random.default_rng(0)
    g = ReferenceFilter(1000, dt, window=20, at=-dt)
    for _ in range(25):
        pos, _, _ = g.update(rng.normal(size=(1000, 2, 3)))
    assert pos.std() < 0.5
    g.restart(np.ones(1000, bool))
    assert (g.count == 0).all()


def test_the_filter_reads_a_longer_preview_and_then_fits_on_both_sides_of_t_k():
    dt, n = 0.01, 2
    f = ReferenceFilter(n, dt, window=20, at=-dt, ahead=10)
    c = np.array([[0.1, -0.2, 0.3], [0.0, 0.5, -0.4]])
    sig = lambda t: 0.2 + c * t + 0.5 * c**2 * t * t  # noqa: E731
    for k in range(30):
        preview = np.stack([sig((k + j) * dt) for j in range(1, 11)], axis=1)
        pos, vel, acc = f.update(preview)
        t = k * dt
        np.testing.assert_allclose(pos, sig(t), atol=1e-12)  # ten samples from the first step on
        np.testing.assert_allclose(vel, c + c**2 * t, atol=1e-9)
        np.testing.assert_allclose(acc, c**2, atol=1e-6)
    # once full, the window holds t_k-9 .. t_k+10, centred on t_k: a quadratic fit is quietest
    # at its centre (std 0.33 of a sample's here, against 0.41 for the window ending at t_k+2)
    rng = np.random.default_rng(0)
    centred = ReferenceFilter(4000, dt, window=20, at=-dt, ahead=10)
    behind = ReferenceFilter(4000, dt, window=20, at=-dt, ahead=2)
    for _ in range(25):
        noise = rng.normal(size=(4000, 10, 3))
        p_centred, _, _ = centred.update(noise)
        p_behind, _, _ = behind.update(noise)
    assert p_centred.std() < 0.85 * p_behind.std(), (p_centred.std(), p_behind.std())


def test_the_filter_and_the_controllers_name_a_preview_they_cannot_read():
    with pytest.raises(InvalidValueError, match="ahead"):
        ReferenceFilter(1, 0.01, window=20, ahead=1)
    with pytest.raises(InvalidValueError, match="ahead"):
        ReferenceFilter(1, 0.01, window=5, ahead=10)
    with pytest.raises(InvalidValueError, match="preview"):
        ReferenceFilter(2, 0.01, window=20, ahead=10).update(np.zeros((2, 2, 3)))
    env = AgileEyeBatchEnv(num_envs=1)  # shows 2 samples ahead
    with pytest.raises(
        InvalidValueError, match=r"preview: .* the env's preview \(2\), got 10 \(build the env"
    ):
        ComputedTorque(env, preview=10)
    with pytest.raises(InvalidValueError, match="preview"):
        PDGravity(env, window=20, preview=3)
    with pytest.raises(InvalidValueError, match="preview: read only by the filter, give window="):
        PDGravity(AgileEyeBatchEnv(num_envs=1, preview=10), preview=10)
    assert ComputedTorque(AgileEyeBatchEnv(num_envs=1, preview=10), preview=10).filter.ahead == 10


def test_computed_torque_on_the_whole_preview_tracks_better_than_on_two_samples():
    # the standard episodes: the figures the README's table quotes
    from masac.training import env_for, make_controller

    env = env_for("computed-torque-preview", 8, seed=0, autoreset=False)
    assert len(env.preview) == 10
    ct = evaluate(ComputedTorque(env), env, seed=2024).rmse_sum
    ahead = evaluate(make_controller("computed-torque-preview", env), env, seed=2024).rmse_sum
    assert round(ct, 4) == 0.0036 and round(ahead, 4) == 0.0018, (ct, ahead)


def test_the_torque_pid_on_the_whole_preview_tracks_better_than_computed_torque_on_two_samples():
    # no model: the README's table quotes it against computed torque (0.0036) and on the same
    # preview (0.0018)
    from masac.training import env_for, make_controller

    env = env_for("pid-torque-preview", 8, seed=0, autoreset=False)
    pid = evaluate(TorquePID(env), env, seed=2024).rmse_sum
    ahead = evaluate(make_controller("pid-torque-preview", env), env, seed=2024).rmse_sum
    assert round(ahead, 4) == 0.0023 and pid > 3 * ahead, (pid, ahead)
    # without its integral (the model-free residual recipe's base) the gravity torques are missing
    pd = evaluate(make_controller("pd-torque-preview", env), env, seed=2024).rmse_sum
    assert round(pd, 4) == 0.0051 and ahead < pd < pid, (pd, ahead, pid)


def test_the_torque_pid_on_a_filter_refuses_what_it_cannot_read():
    env = AgileEyeBatchEnv(num_envs=1)  # shows 2 samples ahead
    with pytest.raises(InvalidValueError, match=r"preview: .* the env's preview \(2\), got 10"):
        TorquePID(env, window=30, preview=10)
    with pytest.raises(InvalidValueError, match="preview: read only by the filter, give window="):
        TorquePID(env, preview=10)
    with pytest.raises(InvalidValueError, match="window"):
        TorquePID(env, window=2)
    assert TorquePID(AgileEyeBatchEnv(num_envs=1, preview=10), window=30, preview=10).filter.ahead == 10
    assert TorquePID(env, window=20).name == "TorquePID(kp=20, ki=100, kd=0.2, window=20)"


def test_the_torque_pid_without_an_integral_limit_keeps_its_integral_term_within_the_torque_limit():
    env = AgileEyeBatchEnv(num_envs=1, preview=10)
    pid = TorquePID(env, kp=0.0, ki=1000.0, kd=0.0, integral_limit=None)
    obs = env.reset(seed=0).copy()
    obs[:, :, 0] += 0.5  # every motor measured 0.5 rad past its reference
    for _ in range(200):  # unbounded, the integral would reach -1 rad s (a term of -1000 N m)
        pid.predict(obs)
    np.testing.assert_allclose(pid.ki * pid.integral, -env.sim.limits["torque_limit"])


def test_the_torque_pid_on_a_filter_restarts_it_with_each_episode():
    # the filter's history is per episode: a robot that starts a new one commands as a fresh
    # controller does on the same observation
    env = AgileEyeBatchEnv(num_envs=2, seed=3, episode_steps=5, preview=10)
    pid = TorquePID(env, window=30, preview=10)
    obs = env.reset(seed=3)
    for _ in range(5):  # the fifth step ends both episodes and the env starts new ones
        obs = env.step(pid.predict(obs)[0])[0]
    fresh = AgileEyeBatchEnv(num_envs=2, seed=3, episode_steps=5, preview=10)
    np.testing.assert_array_equal(
        pid.predict(obs)[0], TorquePID(fresh, window=30, preview=10).predict(obs)[0]
    )


def test_computed_torque_tracks_better_with_faster_gains_up_to_the_control_periods_limit():
    # the model_based module's docs: 60 rad/s (the published baseline) 0.0036, 120 rad/s at
    # damping 0.7 0.0029, 140 rad/s past the 10 ms period's limit
    env = AgileEyeBatchEnv(num_envs=8, autoreset=False, seed=0)
    fast = evaluate(ComputedTorque(env, kp=120.0**2, kd=168.0, window=30), env, seed=2024).rmse_sum
    too_fast = evaluate(ComputedTorque(env, kp=140.0**2, kd=196.0, window=30), env, seed=2024).rmse_sum
    assert round(fast, 4) == 0.0029 and too_fast > 2 * fast, (fast, too_fast)


def short_env(**kw):
    return AgileEyeBatchEnv(num_envs=4, autoreset=False, episode_steps=400, seed=0, **kw)


def test_model_based_controllers_track_better_than_the_torque_pid():
    env = short_env()
    pid = evaluate(TorquePID(env), env, seed=7).rmse_sum
    pdg = evaluate(PDGravity(env), env, seed=7).rmse_sum
    ct = evaluate(ComputedTorque(env), env, seed=7).rmse_sum
    assert ct < pdg < pid, (ct, pdg, pid)
    assert ct < 0.006


def test_pd_gravity_on_the_filtered_reference_tracks_better_than_on_the_shown_one():
    # the standard episodes (8 of 20 s, seed 2024): the figures docs/learners.md quotes
    env = AgileEyeBatchEnv(num_envs=8, autoreset=False, seed=0)
    shown = evaluate(PDGravity(env), env, seed=2024).rmse_sum
    filtered = PDGravity(env, window=20)
    assert filtered.name == "PD+gravity(kp=20, kd=0.22, window=20)"
    fit = evaluate(filtered, env, seed=2024).rmse_sum
    assert round(shown, 4) == 0.0066 and round(fit, 4) == 0.0048, (shown, fit)


def test_model_error_hurts_the_model_based_controller():
    nominal = evaluate(ComputedTorque(short_env()), short_env(), seed=7)
    env = short_env(perturb="mismatch")
    perturbed = evaluate(ComputedTorque(env), env, seed=7)
    assert perturbed.rmse_sum > 1.1 * nominal.rmse_sum


def test_a_controller_restarts_its_memory_with_each_episode():
    env = short_env()
    ct = ComputedTorque(env)
    first = evaluate(ct, env, seed=3)
    again = evaluate(ct, env, seed=3)  # the same controller object, a second run
    np.testing.assert_array_equal(first.rmse, again.rmse)
    fresh = evaluate(ComputedTorque(env), env, seed=3)
    np.testing.assert_array_equal(first.rmse, fresh.rmse)


def test_controllers_refuse_envs_they_cannot_run():
    with pytest.raises(InvalidValueError, match="tracking"):
        PDGravity(AgileEyeBatchEnv(num_envs=1, observation="paper"))
    with pytest.raises(InvalidValueError, match="torque mode"):
        ComputedTorque(AgileEyeBatchEnv(num_envs=1, control_mode="velocity"))
    with pytest.raises(InvalidValueError, match="window"):
        ComputedTorque(AgileEyeBatchEnv(num_envs=1), window=2)


def test_single_agent_observations_give_the_same_torques():
    multi = AgileEyeBatchEnv(num_envs=2, seed=1)
    single = AgileEyeBatchEnv(num_envs=2, seed=1, agents="single")
    a, _ = ComputedTorque(multi).predict(multi.reset(seed=4))
    b, _ = ComputedTorque(single).predict(single.reset(seed=4))
    np.testing.assert_allclose(a.reshape(2, 3), b.reshape(2, 3), atol=1e-12)


def test_a_longer_preview_does_not_move_the_bed_state_the_controllers_read():
    short = AgileEyeBatchEnv(num_envs=2, seed=1)
    long = AgileEyeBatchEnv(num_envs=2, seed=1, preview=5)
    a, _ = PDGravity(short).predict(short.reset(seed=4))
    b, _ = PDGravity(long).predict(long.reset(seed=4))
    np.testing.assert_array_equal(a, b)
