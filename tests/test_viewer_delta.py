"""The 3D viewer draws robots it does not know: the Delta from its robot file and its simulator's
own body poses (masac view/render --robot delta). The scene shows the simulator's poses at every
step, the ghost is the robot placed at the clean reference, the recording's RMSE is the batch's
metric, overlaid robots share one base, the HTML recording carries the plots, a headless
Chromium draws the Delta and follows its timeline, and mistakes are one line with exit 2."""

from __future__ import annotations

import tomllib

import numpy as np
import pytest
from masac.robots import make_batch, robot_file_text
from masac.robots.controllers import ComputedTorque, PDGravity, run_episodes
from masac.viewer.recording import record_robot_episode
from masac.viewer.sources import record_sources
from test_viewer import browser, masac, one_line_error  # noqa: F401 (browser: the headless Chromium fixture)

SEED = 2024


def rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    w, r = q[0], q[1:]
    t = 2.0 * np.cross(r, v)
    return v + w * t + np.cross(r, t)


# ----------------------------------------------------------------------------------------------
# the recording


def test_recorded_poses_equal_the_simulators_every_step():
    rec = record_robot_episode(
        PDGravity(), make_batch("delta", num_envs=2, seed=SEED), episode=1, seconds=1.0
    )
    assert rec.body_names == [
        "base", "upper_arm_1", "upper_arm_2", "upper_arm_3", "forearm_1", "forearm_2", "forearm_3", "platform",
    ]  # fmt: skip
    sim = make_batch("delta", num_envs=2, seed=SEED)
    ctl = PDGravity()
    ctl.reset(sim)
    np.testing.assert_array_equal(rec.poses[0], sim.body_poses()[1])
    for k in range(rec.steps):
        sim.step(ctl.command(sim))
        np.testing.assert_array_equal(rec.poses[k + 1], sim.body_poses()[1], err_msg=f"step {k}")
        np.testing.assert_array_equal(rec.torque[k + 1], sim.motor_torque[1])
        np.testing.assert_array_equal(rec.theta[k + 1], sim.theta[1])
        np.testing.assert_array_equal(rec.poses[k + 1, 7, :3], sim.pose[1])  # the platform body is the pose
    assert rec.steps == 100 and np.abs(rec.poses[:, 7, :3] - rec.poses[0, 7, :3]).max() > 1e-3


def test_the_recordings_rmse_is_the_batchs_metric():
    sim = make_batch("delta", num_envs=3, seed=SEED)
    rec = record_robot_episode(ComputedTorque(), sim, episode=2, seconds=0.8)
    measured = run_episodes("delta", ComputedTorque(), episodes=3, seed=SEED, steps=80)
    np.testing.assert_allclose(rec.rmse, measured.per_motor_rmse[2], rtol=1e-12, atol=0)
    assert not np.allclose(measured.per_motor_rmse[2], measured.per_motor_rmse[0])


def test_a_viewed_episode_is_the_evaluated_one():
    """masac view --robot delta shows robot K of masac evaluate --robot delta's batch: the
    scenario's env of the Delta, the baselines as env policies."""
    from masac.evaluation import Scenario, evaluate
    from masac.training import env_for, make_controller
    from masac.viewer.recording import record_episode

    scenario = Scenario(episodes=3, seed=SEED, episode_steps=120)
    env = scenario.env(env_for("pd-gravity", 1, robot="delta").spec_dict())
    measured = evaluate(make_controller("pd-gravity", env), env, seed=SEED)
    env = scenario.env(env_for("pd-gravity", 1, robot="delta").spec_dict())
    rec = record_episode(make_controller("pd-gravity", env), env, seed=SEED, episode=2)
    assert rec.steps == 120 and rec.body_names[-1] == "platform"
    np.testing.assert_allclose(rec.rmse, measured.rmse[2], rtol=1e-12, atol=0)
    viewed = record_sources(["pd-gravity"], robot="delta", episode=2, seconds=1.2)[0]
    np.testing.assert_array_equal(viewed.poses, rec.poses)  # the same episode, its first 1.2 s


def test_the_ghost_is_the_robot_at_the_clean_reference():
    rec = record_sources(["pd-gravity"], robot="delta", seconds=0.5)[0]
    geometry = tomllib.loads(robot_file_text("delta"))["geometry"]
    sim = make_batch("delta", num_envs=1, reference="home", seed=0)
    for k in range(0, rec.steps + 1, 5):
        sim.reset(theta=rec.theta_ref[k][None])
        np.testing.assert_array_equal(rec.ghost[k], sim.body_poses()[0])
        # its forearms reach its platform's joints (the reference position, by FK)
        p = rec.ghost[k, 7, :3]
        for i in range(3):
            e = np.array([np.cos(2 * np.pi * i / 3), np.sin(2 * np.pi * i / 3), 0.0])
            fore = rec.ghost[k, 4 + i]
            tip = fore[:3] + rotate(fore[3:], np.array([0.0, 0.0, -geometry["forearm_length"]]))
            np.testing.assert_allclose(tip, p + geometry["platform_radius"] * e, atol=1e-9)
    assert np.abs(rec.ghost[:, 7] - rec.poses[:, 7]).max() > 1e-5  # tracking is not perfect


def test_the_drawing_comes_from_the_robot_file(tmp_path):
    import re

    text = robot_file_text("delta")
    text = re.sub(r"(?m)^forearm_length = \S+", "forearm_length = 1.1", text)
    text = re.sub(r"(?m)^mass = 0\.0 ", "mass = 0.5 ", text)
    assert tomllib.loads(text)["payload"]["mass"] == 0.5
    path = tmp_path / "long_delta.toml"
    path.write_text(text)
    sim = make_batch(path, num_envs=1, seed=0)
    rec = record_robot_episode(PDGravity(), sim, seconds=0.1)
    bar = next(s for s in rec.shapes["forearm_2"] if s.role == "link")
    assert np.linalg.norm(bar.points[1] - bar.points[0]) == pytest.approx(1.1, rel=1e-12)
    assert any(s.role == "payload" for s in rec.shapes["platform"])
    assert not any(s.role == "payload" for s in make_batch("delta", 1, seed=0).body_shapes()["platform"])


# ----------------------------------------------------------------------------------------------
# the scene


def test_the_scene_shows_the_recorded_poses_side_by_side_and_overlaid():
    pytest.importorskip("viser")
    from masac.viewer.scene import OVERLAY_OPACITY
    from masac.viewer.server import ViewerServer

    recs = record_sources(["pd-gravity", "computed-torque"], robot="delta", seconds=0.4)
    for layout in ("side", "overlay"):
        with ViewerServer(recs, port=0, layout=layout) as server:
            scene = server.scene
            for k in range(recs[0].steps + 1):
                server.seek(k)
                for j, rec in enumerate(recs):
                    for b in range(len(rec.body_names)):
                        np.testing.assert_allclose(scene.body_pose(j, b), rec.poses[k, b], rtol=0, atol=1e-12)
            roots = [server.server.scene._handle_from_node_name.get(f"/robot_{j}") for j in range(2)]
            xs = [float(r.position[0]) for r in roots]
            if layout == "overlay":
                assert xs == [0.0, 0.0]  # one base
                # the second robot translucent, and only the first has a ghost (one reference)
                handles = server.server.scene._handle_from_node_name
                second = [h for n, h in handles.items() if n.startswith("/robot_1/upper_arm_1/")]
                first = [h for n, h in handles.items() if n.startswith("/robot_0/upper_arm_1/")]
                assert second and all(h.opacity == OVERLAY_OPACITY for h in second)
                assert all(getattr(h, "opacity", None) in (None, 1.0) for h in first)
                assert not any(n.startswith("/robot_1/ghost") for n in handles)
                assert any(n.startswith("/robot_0/ghost") for n in handles)
            else:
                assert xs[1] - xs[0] > 1.0  # a robot's size apart


def test_a_bad_layout_is_named():
    pytest.importorskip("viser")
    from masac.errors import InvalidValueError
    from masac.viewer.server import ViewerServer

    recs = record_sources(["pd-gravity"], robot="delta", seconds=0.1)
    with pytest.raises(InvalidValueError, match="layout: expected one of side, overlay"):
        ViewerServer(recs, port=0, layout="stacked")


def test_the_html_recording_holds_the_plots_and_their_marker_follows_the_timeline(tmp_path):
    pytest.importorskip("viser")
    import viser
    from masac.viewer import quiet_viser, stop_quietly
    from masac.viewer.scene import RobotScene

    recs = record_sources(["pd-gravity", "computed-torque"], robot="delta", seconds=0.5)
    with quiet_viser():
        server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        scene = RobotScene(server, recs, layout="overlay")
        scene.add_plots()
        names = set(server.scene._handle_from_node_name)
        for p in range(4):  # error and torque of each controller
            assert {f"/plots/p{p}/motor1", f"/plots/p{p}/motor3", f"/plots/p{p}/marker"} <= names
        scene.show(0)
        start = scene.plot_marker(0)
        scene.show(25)
        middle = scene.plot_marker(0)
        scene.show(50)
        end = scene.plot_marker(0)
        assert middle - start == pytest.approx((end - start) / 2, rel=1e-9) and end > start
    finally:
        stop_quietly(server)
    from masac.viewer.export import scene_bytes

    with_plots = scene_bytes(recs, fps=10, html=False)
    without = scene_bytes(recs, fps=10, html=False, plots=False)
    assert len(with_plots) > len(without) + 1000  # the curves are in the file


# ----------------------------------------------------------------------------------------------
# a real browser


def test_the_page_draws_the_delta_and_follows_its_timeline(browser):  # noqa: F811 (the fixture)
    from masac.viewer.server import ViewerServer
    from test_viewer import PLAY_BUTTON, canvas, changed, drawn, offsite, until

    recs = record_sources(["pd-gravity", "computed-torque"], robot="delta", seconds=3.0)
    with ViewerServer(recs, port=0) as server:
        browser.requests.clear()
        browser.goto(server.url)
        assert browser.wait_for(f"!!{PLAY_BUTTON}", timeout=120), "no Play button on the page"
        assert until(lambda: drawn(canvas(browser)) > 0.02, browser, 120), "the canvas stays blank"
        browser.pump(2.0)
        first = canvas(browser)
        server.seek(250)
        assert until(lambda: changed(canvas(browser), first) > 0.05, browser, 120), (
            "the picture must change when the timeline moves"
        )
        assert offsite(browser, server.url) == []


def test_an_env_of_the_delta_is_recorded_from_its_simulators_poses():
    """record_episode (masac train --view, models) takes the Delta's batched env too."""
    from masac.envs import RobotBatchEnv
    from masac.robots.controllers import EnvPolicy
    from masac.viewer.recording import record_episode

    env = RobotBatchEnv(2, robot="delta", autoreset=False)
    rec = record_episode(EnvPolicy(PDGravity()), env, seed=SEED, episode=1, seconds=0.3)
    again = RobotBatchEnv(2, robot="delta", autoreset=False)
    policy = EnvPolicy(PDGravity())
    policy.bind(again)
    obs = again.reset(seed=SEED)
    np.testing.assert_array_equal(rec.poses[0], again.sim.body_poses()[1])
    for k in range(rec.steps):
        obs, *_ = again.step(policy.predict(obs)[0])
        np.testing.assert_array_equal(rec.poses[k + 1], again.sim.body_poses()[1], err_msg=f"step {k}")
    assert rec.steps == 30 and rec.body_names[-1] == "platform"


# ----------------------------------------------------------------------------------------------
# the command line


def test_render_writes_a_delta_html_page(tmp_path):
    pytest.importorskip("viser")
    r = masac(
        "render", "computed-torque", "--robot", "delta", "--format", "html", "--seconds", "1",
        "--layout", "overlay", "--out", tmp_path / "delta.html", cwd=tmp_path,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("wrote ") and "100 control steps" in r.stdout
    assert (tmp_path / "delta.html").stat().st_size > 100_000


def test_command_line_mistakes_are_one_line(tmp_path):
    pytest.importorskip("viser")
    r = masac("view", "pd-gravity", "--robot", "hexapod", "--port", "0", cwd=tmp_path)
    one_line_error(r, "--robot", "hexapod")
    r = masac(
        "render",
        "pd-gravity",
        "--robot",
        "hexapod",
        "--format",
        "html",
        "--out",
        tmp_path / "x.html",
        cwd=tmp_path,
    )
    one_line_error(r, "--robot", "hexapod")
    assert not (tmp_path / "x.html").exists()
    r = masac("view", "computed-torque-robust", "--robot", "delta", "--port", "0", cwd=tmp_path)
    one_line_error(r, "controllers", "computed-torque-robust", "pd-gravity")
    r = masac("view", "pd-gravity", "--robot", "delta", "--layout", "stacked", "--port", "0", cwd=tmp_path)
    one_line_error(r, "--layout", "stacked")
    r = masac("view", "pd-gravity", "--robot", tmp_path / "missing.toml", "--port", "0", cwd=tmp_path)
    one_line_error(r, "--robot", "missing.toml")


def test_a_model_of_the_delta_is_viewed_beside_the_baselines(tmp_path):
    """A learner trained on the Delta runs on it, and the baselines follow it; a --robot of
    another robot is refused, naming robot."""
    from masac.errors import InvalidValueError
    from masac.training import env_for, make_controller

    model = tmp_path / "delta.pt"
    make_controller("masac", env_for("masac", 1, robot="delta"), seed=0, learning_starts=10).save(model)
    recs = record_sources([str(model), "pd-gravity"], seconds=0.2)
    # the untrained learner may drive its robot to a position limit first (its episode ends)
    assert recs[1].steps == 20 and 1 <= recs[0].steps <= 20
    assert all(r.body_names[1] == "upper_arm_1" for r in recs)
    n = recs[0].steps  # (a truncating step ends before its instant: compare those before it)
    np.testing.assert_array_equal(recs[0].theta_ref[:n], recs[1].theta_ref[:n])  # one episode
    with pytest.raises(InvalidValueError, match="robot: agile_eye: .*trained on the delta"):
        record_sources([str(model)], robot="agile_eye", seconds=0.1)


def test_the_agile_eye_through_the_robot_interface_is_drawn_from_the_same_bodies():
    """The generic layer's Agile Eye names the same rapier bodies as its own simulator, at the
    same poses in the world frame (B turned by CAM^T, camera up, the bed at rest), and draws
    its links on the spheres of its robot file."""
    from masac import kinematics as kin
    from masac.sim import AgileEyeSim
    from test_viewer import rotation

    generic = make_batch("agile_eye", num_envs=1, seed=3)
    own = AgileEyeSim(num_envs=1, bed=False, reference=False, seed=0)
    assert generic.body_names == own.body_names
    own.reset(theta=generic.theta, thetadot=np.zeros((1, 3)))
    for mine, theirs in zip(generic.body_poses()[0], own.body_poses()[0], strict=True):
        np.testing.assert_allclose(theirs[:3], mine[:3], atol=1e-12)
        np.testing.assert_allclose(rotation(theirs[3:]), rotation(mine[3:]), atol=1e-9)
    # the world frame is not B: the platform is drawn turned by CAM^T from rapier's pose in B
    platform = generic.body_names.index("platform")
    drawn = rotation(generic.body_poses()[0][platform][3:])
    np.testing.assert_allclose(drawn, kin.CAM.T @ generic.pose[0], atol=1e-9)
    geometry = tomllib.loads(generic.robot_toml)["geometry"]
    shapes = generic.body_shapes()
    for name, radius in (("proximal_2", "proximal_radius"), ("distal_3", "distal_radius")):
        arc = next(s for s in shapes[name] if s.kind == "tube")
        np.testing.assert_allclose(np.linalg.norm(arc.points, axis=1), geometry[radius], rtol=1e-12)
