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
        pos, vel, acc = f.update(sig((k + 1) * dt), sig((k + 2) * dt))
        t = k * dt
        if k >= 2:  # from three samples on the fit is exact
            np.testing.assert_allclose(pos, sig(t), atol=1e-12)
            np.testing.assert_allclose(vel, c + c**2 * t, atol=1e-9)
            np.testing.assert_allclose(acc, c**2, atol=1e-6)
    # on pure noise of std 1 the position estimate's spread is far below 1
    rng = np.random.default_rng(0)
    g = ReferenceFilter(1000, dt, window=20, at=-dt)
    for _ in range(25):
        pos, _, _ = g.update(rng.normal(size=(1000, 3)), rng.normal(size=(1000, 3)))
    assert pos.std() < 0.5
    g.restart(np.ones(1000, bool))
    assert (g.count == 0).all()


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
