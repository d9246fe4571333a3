"""The controllers built for model error: the predictive computed torque (a known actuation
delay compensated by a forward step of the nominal model) and the baselines tuned for the
randomized robots the learned ``robust`` recipe trains on."""

import csv
from pathlib import Path

import numpy as np
import pytest
from masac.agents.pid import TorquePID
from masac.controllers import (
    ROBUST_GAINS,
    ComputedTorque,
    PDGravity,
    PredictiveComputedTorque,
    predict_motion,
)
from masac.dynamics import RobotModel
from masac.envs import AgileEyeBatchEnv
from masac.errors import InvalidValueError
from masac.evaluation import evaluate
from masac.robustness import baseline_entries, evaluate_model_error, format_model_error_table
from masac.sim import AgileEyeSim
from masac.training import env_for, make_controller


def fine_midpoint(model, theta, thetadot, tau, bed9, duration, steps=1000):
    """An independent reference: the explicit midpoint rule in many small steps, the bed
    moving at constant acceleration."""

    def bed(t):
        angles = bed9[:, :3] + bed9[:, 3:6] * t + 0.5 * bed9[:, 6:] * t * t
        return np.concatenate([angles, bed9[:, 3:6] + bed9[:, 6:] * t, bed9[:, 6:]], axis=1)

    q, qd, h = theta.copy(), thetadot.copy(), duration / steps
    for i in range(steps):
        t = i * h
        a = model.forward_dynamics(q, qd, tau, bed(t))
        q_mid, qd_mid = q + 0.5 * h * qd, qd + 0.5 * h * a
        q, qd = q + h * qd_mid, qd + h * model.forward_dynamics(q_mid, qd_mid, tau, bed(t + 0.5 * h))
    return q, qd


def test_the_prediction_step_integrates_the_nominal_dynamics():
    model = RobotModel()
    rng = np.random.default_rng(0)
    theta = rng.uniform(-0.3, 0.3, (4, 3))
    thetadot = rng.uniform(-2.0, 2.0, (4, 3))
    tau = rng.uniform(-0.3, 0.3, (4, 3))
    bed9 = np.concatenate(
        [rng.uniform(-0.2, 0.2, (4, 3)), rng.uniform(-1, 1, (4, 3)), rng.uniform(-5, 5, (4, 3))], 1
    )
    q, qd, bed_end = predict_motion(model, theta, thetadot, tau, bed9, 0.01)
    q_ref, qd_ref = fine_midpoint(model, theta, thetadot, tau, bed9, 0.01)
    # the motion over one period is large against the integration error
    assert np.abs(qd - thetadot).max() > 0.1
    np.testing.assert_allclose(q, q_ref, atol=1e-8)
    np.testing.assert_allclose(qd, qd_ref, atol=1e-6)
    np.testing.assert_allclose(bed_end[:, 3:6], bed9[:, 3:6] + 0.01 * bed9[:, 6:])


def test_the_prediction_step_agrees_with_the_nominal_simulator():
    # the simulated nominal robot (rapier, bed at rest) driven one period by the same torques
    rng = np.random.default_rng(1)
    theta = rng.uniform(-0.3, 0.3, (4, 3))
    thetadot = rng.uniform(-2.0, 2.0, (4, 3))
    tau = rng.uniform(-0.3, 0.3, (4, 3))
    sim = AgileEyeSim(num_envs=4, bed=False, seed=0)
    sim.reset(theta=theta, thetadot=thetadot)
    sim.step(tau)
    q, qd, _ = predict_motion(RobotModel(), theta, thetadot, tau, np.zeros((4, 9)), sim.control_period)
    # the speed change over the period (up to 2 rad/s here) is predicted within 1 %
    change = np.abs(sim.thetadot - thetadot).max()
    assert change > 1.0
    assert np.abs(qd - sim.thetadot).max() < 0.01 * change
    # the displacement beyond "speed held" within 12 %: the simulator's semi-implicit Euler
    # steps of 1 ms move 10 % further than the exact motion under a constant acceleration
    beyond = np.abs(sim.theta - theta - thetadot * sim.control_period).max()
    assert np.abs(q - sim.theta).max() < 0.12 * beyond


def short_env(**kw):
    return AgileEyeBatchEnv(num_envs=4, autoreset=False, episode_steps=400, seed=0, **kw)


def test_the_predictive_computed_torque_cancels_one_period_of_delay():
    env = short_env(perturb="delay")
    plain = evaluate(ComputedTorque(env), env, seed=7)
    predictive = evaluate(PredictiveComputedTorque(env), env, seed=7)
    exact = evaluate(ComputedTorque(short_env()), short_env(), seed=7)  # no delay at all
    assert predictive.completed.all()
    # the delay makes the plain computed torque oscillate (it falls in longer episodes)
    assert plain.rmse_sum > 10.0 * predictive.rmse_sum, (plain.rmse_sum, predictive.rmse_sum)
    # with the delay predicted, it tracks within 2x of computed torque on a robot without delay
    assert predictive.rmse_sum < 2.0 * exact.rmse_sum, (predictive.rmse_sum, exact.rmse_sum)


def test_the_predictive_computed_torque_starts_each_episode_with_nothing_pending():
    env = short_env(perturb="delay")
    ct = PredictiveComputedTorque(env)
    first = evaluate(ct, env, seed=3)
    again = evaluate(ct, env, seed=3)
    np.testing.assert_array_equal(first.rmse, again.rmse)
    assert ct.name == "predictive computed torque(kp=3600, kd=120, window=20, delay=1)"


@pytest.mark.parametrize("delay", [0, -1, 1.5, True])
def test_the_predictive_computed_torque_refuses_a_delay_it_cannot_compensate(delay):
    with pytest.raises(InvalidValueError, match="delay"):
        PredictiveComputedTorque(short_env(), delay=delay)


RESULTS = Path(__file__).resolve().parents[1] / "results" / "model_based"


def best_tuned_candidate(name: str) -> dict:
    """The best candidate of the committed tuning of ``name`` (lowest objective)."""
    with (RESULTS / f"tuning_{name.replace('-', '_')}.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) >= 20  # the grid was searched, not one point tried
    return min(rows, key=lambda r: float(r["objective"]))


def test_the_robust_baselines_run_with_the_gains_their_tuning_found():
    env = env_for("pd-gravity-robust", 2)
    pd = make_controller("pd-gravity-robust", env)
    best = best_tuned_candidate("pd-gravity-robust")
    assert isinstance(pd, PDGravity) and (pd.kp, pd.kd) == (float(best["kp"]), float(best["kd"]))

    ct = make_controller("computed-torque-robust", env)
    best = best_tuned_candidate("computed-torque-robust")
    w, zeta = float(best["w"]), float(best["zeta"])
    assert isinstance(ct, ComputedTorque) and not isinstance(ct, PredictiveComputedTorque)
    assert (ct.kp, ct.kd, ct.window) == pytest.approx((w * w, 2 * zeta * w, int(best["window"])))

    pid = make_controller("pid-torque-robust", env)
    best = best_tuned_candidate("pid-torque-robust")
    assert isinstance(pid, TorquePID)
    assert (pid.kp, pid.ki, pid.kd) == (float(best["kp"]), float(best["ki"]), float(best["kd"]))
    # and the tuning was for the learner's randomization, on training seeds only
    assert best["randomize"] == "default" and "2024" not in best["seeds"].split()

    assert ROBUST_GAINS["pd-gravity-robust"] == {"kp": pd.kp, "kd": pd.kd}
    predictive = make_controller("computed-torque-predictive", env)
    assert isinstance(predictive, PredictiveComputedTorque) and predictive.delay == 1


@pytest.mark.parametrize(
    ("nominal", "robust"), [("pd-gravity", "pd-gravity-robust"), ("pid-torque", "pid-torque-robust")]
)
def test_gains_tuned_for_model_error_keep_a_delayed_robot_up(nominal, robust):
    # a few training episodes (seed 0) with one period of delay: the nominal gains fall
    env = AgileEyeBatchEnv(num_envs=3, autoreset=False, episode_steps=300, seed=0, perturb="delay")
    before = evaluate(make_controller(nominal, env), env, seed=0)
    after = evaluate(make_controller(robust, env), env, seed=0)
    assert not before.completed.any()
    assert after.completed.all()
    assert after.rmse_sum < 0.1 * before.rmse_sum, (after.rmse_sum, before.rmse_sum)


def test_computed_torque_tuned_for_model_error_tracks_a_delayed_robot():
    env = AgileEyeBatchEnv(num_envs=3, autoreset=False, episode_steps=300, seed=0, perturb="delay")
    before = evaluate(make_controller("computed-torque", env), env, seed=0)
    after = evaluate(make_controller("computed-torque-robust", env), env, seed=0)
    assert after.completed.all()
    assert after.rmse_sum < 0.5 * before.rmse_sum, (after.rmse_sum, before.rmse_sum)


def test_the_model_error_table_counts_the_episodes_that_fell():
    results = evaluate_model_error(
        baseline_entries(["pd-gravity", "pd-gravity-robust"]), ["delay"], episodes=2, episode_steps=200
    )
    nominal, robust = results
    assert nominal.fell == {"nominal": 0, "delay": 2} and robust.fell == {"nominal": 0, "delay": 0}
    assert nominal.row()["delay_fell"] == 2
    text = format_model_error_table(results)
    assert "2/2 fell" in text.splitlines()[2] and "fell" not in text.splitlines()[3]


def test_the_new_names_are_named_controllers_but_not_in_the_nominal_comparison():
    from masac.cli import build_parser
    from masac.training import BASELINES, CONTROLLERS, MODEL_ERROR_BASELINES

    assert set(MODEL_ERROR_BASELINES) <= set(CONTROLLERS) and not set(MODEL_ERROR_BASELINES) & set(BASELINES)
    # masac render takes them as it takes a baseline; the model-error tables list them
    args = build_parser().parse_args(["render", "computed-torque-predictive"])
    assert args.controller == "computed-torque-predictive"
    entries = baseline_entries()
    assert [name for name, _, _ in entries][-7:] == [
        "PID (torque, tuned for model error)",
        "PD + gravity (tuned for model error)",
        "computed torque (tuned for model error)",
        "computed torque (predicting 1 period of delay)",
        "computed torque (filter on a preview of 10)",
        "PID (torque, on a fit of the preview of 10)",
        "PD (torque, on a fit of the preview of 10)",
    ]
    # the preview baselines' env shows them the 10 samples their filters read
    assert {entry[1]["preview"] for entry in entries[-3:]} == {10} and entries[0][1]["preview"] == 2
