"""The 3D viewer (masac view, masac render --format html|viser): the scene shows the simulator's
own body poses, every step; the page loads in a real (headless) browser, draws the robot, moves
with its timeline and answers its controls; recordings open without masac; mistakes are one
line and exit 2. Servers bind 127.0.0.1 and are stopped by the tests themselves."""

from __future__ import annotations

import shutil
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from masac import kinematics as kin
from masac.errors import MissingDependencyError
from masac.evaluation import Scenario, evaluate
from masac.sim import AgileEyeSim, default_robot_toml
from masac.training import env_for, make_controller
from masac.viewer.recording import record_episode

MASAC_CLI = str(Path(sys.executable).with_name("masac"))
SEED = 2024


def masac(*args, cwd, timeout=600):
    return subprocess.run(
        [MASAC_CLI, *map(str, args)], capture_output=True, text=True, timeout=timeout, cwd=cwd
    )


def one_line_error(r, argument: str, *words: str):
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert f"argument {argument}" in lines[0], lines[0]
    for w in words:
        assert w in lines[0], lines[0]


def baseline_episode(algo: str = "pd-gravity", episodes: int = 1, episode: int = 0, seconds=None):
    scenario = Scenario(episodes=episodes, seed=SEED)
    env = scenario.env(env_for(algo, 1).spec_dict())
    return record_episode(make_controller(algo, env), env, seed=SEED, episode=episode, seconds=seconds)


def rotation(q: np.ndarray) -> np.ndarray:
    """The rotation matrix of a unit quaternion (w, x, y, z)."""
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def base_in_world(sim: AgileEyeSim, i: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Where the bed carries the base: ``R_WB = R_bed CAM^T`` and O, from the bed angles."""
    roll, pitch, yaw = sim.bed_euler[i]
    r_bed = kin.euler_zyx_to_R([yaw, pitch, roll])
    depth = sim.limits["pivot_depth"]
    return r_bed @ kin.CAM.T, depth * (r_bed[:, 2] - np.array([0.0, 0.0, 1.0]))


# ----------------------------------------------------------------------------------------------
# the simulator's body poses


def test_body_poses_are_the_simulated_bodies_carried_by_the_bed():
    sim = AgileEyeSim(num_envs=2, seed=3)
    assert sim.body_names == [
        "base", "proximal_1", "proximal_2", "proximal_3", "distal_1", "distal_2", "distal_3", "platform",
    ]  # fmt: skip
    moved = 0.0
    for k in range(40):
        sim.step(-1.5 * (sim.theta - sim.theta_ref_next) - 0.05 * sim.thetadot)
        poses = sim.body_poses()
        assert poses.shape == (2, 8, 7)
        for i in range(2):
            r_wb, o = base_in_world(sim, i)
            np.testing.assert_allclose(poses[i, :, :3], np.broadcast_to(o, (8, 3)), atol=1e-12)
            np.testing.assert_allclose(rotation(poses[i, 0, 3:]), r_wb, atol=1e-12)
            np.testing.assert_allclose(rotation(poses[i, 7, 3:]), r_wb @ sim.platform_R[i], atol=1e-9)
            for leg in range(3):
                u = np.eye(3)[leg]
                t = sim.theta[i, leg]
                rot_u = (
                    np.cos(t) * np.eye(3)
                    + np.sin(t) * np.cross(np.eye(3), u)
                    + (1 - np.cos(t)) * np.outer(u, u)
                )
                np.testing.assert_allclose(rotation(poses[i, 1 + leg, 3:]), r_wb @ rot_u, atol=1e-9)
            moved = max(moved, float(np.linalg.norm(o)))
    assert moved > 1e-3, "the bed must move the robot for the test to see it"


def test_a_recording_is_the_evaluated_episode():
    """Recording an episode (poses read every step, the ghost placed by a second simulator)
    runs exactly the episode masac evaluate measures: robot K of the scenario's batch."""
    scenario = Scenario(episodes=3, seed=SEED, episode_steps=150)
    env = scenario.env(env_for("pd-gravity", 1).spec_dict())
    measured = evaluate(make_controller("pd-gravity", env), env, seed=SEED)
    env = scenario.env(env_for("pd-gravity", 1).spec_dict())
    rec = record_episode(make_controller("pd-gravity", env), env, seed=SEED, episode=2)
    assert rec.steps == 150
    np.testing.assert_array_equal(rec.rmse, measured.rmse[2])
    assert not np.array_equal(measured.rmse[2], measured.rmse[0])


def test_recorded_poses_equal_the_simulators_every_step():
    rec = baseline_episode(seconds=1.5)
    scenario = Scenario(episodes=1, seed=SEED)
    env = scenario.env(env_for("pd-gravity", 1).spec_dict())
    ctl = make_controller("pd-gravity", env)
    ctl.bind(env)
    obs = env.reset(seed=SEED)
    np.testing.assert_array_equal(rec.poses[0], env.sim.body_poses()[0])
    for k in range(rec.steps):
        obs, *_ = env.step(ctl.predict(obs, deterministic=True)[0])
        np.testing.assert_array_equal(rec.poses[k + 1], env.sim.body_poses()[0], err_msg=f"step {k}")
        np.testing.assert_array_equal(rec.torque[k + 1], env.sim.motor_torque[0])
        np.testing.assert_array_equal(rec.theta[k + 1], env.sim.theta[0])
    assert np.abs(rec.torque).max() > 0.0


def test_the_ghost_is_the_reference_carried_by_the_bed():
    rec = baseline_episode(seconds=0.5)
    for k in range(0, rec.steps + 1, 7):
        r_wb = rotation(rec.poses[k, 0, 3:])
        expected = r_wb @ kin.fk(rec.theta_ref[k])
        np.testing.assert_allclose(rotation(rec.ghost[k, 7, 3:]), expected, atol=1e-9)
        np.testing.assert_allclose(rec.ghost[k, 0], rec.poses[k, 0], rtol=0, atol=1e-12)  # the robot's base
    assert np.abs(rec.ghost[:, 7] - rec.poses[:, 7]).max() > 1e-4  # tracking is not perfect


def test_body_shapes_come_from_the_robot_file():
    import tomllib

    from masac.bodies import body_shapes

    sim = AgileEyeSim(num_envs=1, seed=0)
    shapes = sim.body_shapes()
    assert set(shapes) == set(sim.body_names)
    assert all(shapes[name] for name in sim.body_names)
    robot = tomllib.loads(default_robot_toml())
    for r in (0.08, 0.12):
        robot["geometry"]["proximal_radius"] = r
        robot["payload"]["mass"] = 0.05 if r > 0.1 else 0.0
        robot["payload"]["offset"] = [0.0, 0.0, 0.03]
        big = body_shapes(AgileEyeSim(num_envs=1, seed=0, robot=robot).robot_toml)
        arc = next(s for s in big["proximal_1"] if s.kind == "tube")
        np.testing.assert_allclose(np.linalg.norm(arc.points, axis=1), r, rtol=1e-12)
        payloads = [s for s in big["platform"] if s.role == "payload"]
        assert len(payloads) == (1 if r > 0.1 else 0)


# ----------------------------------------------------------------------------------------------
# without viser


def test_without_viser_the_viewer_says_how_to_install_it(monkeypatch, tmp_path, capsys):
    from masac.cli import main
    from masac.viewer import require_viser

    monkeypatch.setitem(sys.modules, "viser", None)  # an import of viser fails
    with pytest.raises(MissingDependencyError, match=r"pip install 'masac\[viewer\]'"):
        require_viser()
    for argv in (
        ["view", "pd-gravity"],
        ["render", "pd-gravity", "--format", "html", "--out", tmp_path / "e.html"],
    ):
        with pytest.raises(SystemExit) as exit_:
            main([str(a) for a in argv])
        assert exit_.value.code == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "pip install 'masac[viewer]'" in err[0], err
    assert not (tmp_path / "e.html").exists()


# ----------------------------------------------------------------------------------------------
# the scene and the server (viser)


def test_the_scene_shows_the_recorded_poses_at_every_instant():
    pytest.importorskip("viser")
    from masac.viewer.server import ViewerServer

    recs = [baseline_episode("pd-gravity", seconds=0.6), baseline_episode("pid-torque", seconds=0.6)]
    with ViewerServer(recs, port=0) as server:
        for k in range(recs[0].steps + 1):
            server.seek(k)
            for j, rec in enumerate(recs):
                for b in range(len(rec.body_names)):
                    np.testing.assert_allclose(
                        server.scene.body_pose(j, b), rec.poses[k, b], rtol=0, atol=1e-12
                    )
        assert server.index == recs[0].steps


def test_a_busy_port_is_refused():
    pytest.importorskip("viser")
    from masac.errors import MasacIOError
    from masac.viewer.server import ViewerServer

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        with pytest.raises(MasacIOError, match=f"127.0.0.1:{port} is in use"):
            ViewerServer([baseline_episode(seconds=0.1)], port=port)


# ----------------------------------------------------------------------------------------------
# a real browser


@pytest.fixture(scope="module")
def browser():
    pytest.importorskip("viser")
    from masac.viewer.browser import Browser, find_chromium

    if find_chromium() is None:
        pytest.skip("no chromium on the PATH: apt-get install chromium (scripts/setup.sh installs it)")
    with Browser(width=1024, height=640, timeout=240) as b:
        yield b


def test_a_closed_browser_leaves_nothing_in_the_temporary_folder(monkeypatch):
    """Chromium's profile and its own temporary files (a killed Chromium leaves its
    ``org.chromium.Chromium.*`` folder behind) go, with the browser, on close."""
    pytest.importorskip("websockets")
    import tempfile

    from masac.viewer.browser import Browser, find_chromium

    if find_chromium() is None:
        pytest.skip("no chromium on the PATH: apt-get install chromium (scripts/setup.sh installs it)")
    # a short folder of its own (pytest's tmp_path is too long for Chromium's socket path)
    scratch = Path(tempfile.mkdtemp(prefix="mc"))
    try:
        monkeypatch.setenv("TMPDIR", str(scratch))
        monkeypatch.setattr(tempfile, "tempdir", str(scratch))
        with Browser(width=320, height=240, timeout=240) as b:
            b.goto("about:blank")
            assert b.evaluate("1 + 1") == 2
            assert list(scratch.iterdir())  # it did write there, while open
        assert list(scratch.iterdir()) == []
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


def canvas(browser) -> np.ndarray | None:
    """The pixels of the page's 3D canvas where no control covers it: left of the control panel
    (of the Play button), above viser's playback bar, below the notices; None while the page
    lays the canvas out (a 300 x 150 default)."""
    from masac.viewer.browser import canvas_box

    box = canvas_box(browser)
    if box is None or box["width"] <= 300 or box["height"] <= 300:
        return None
    browser.evaluate(CLOSE_NOTICES)
    play = browser.evaluate(
        f"(() => {{ const b = {PLAY_BUTTON}; return b ? b.getBoundingClientRect().x : null; }})()"
    )
    right = int(min(box["x"] + box["width"], play - 24 if play else box["x"] + box["width"]))
    top, bottom = int(box["y"]) + 150, int(box["y"] + box["height"]) - 60
    return browser.screenshot()[top:bottom, int(box["x"]) : right].astype(int)


def changed(picture: np.ndarray | None, before: np.ndarray) -> float:
    """The mean change of the pixels from ``before`` (0 while there is no picture)."""
    if picture is None or picture.shape != before.shape:
        return 0.0
    return float(np.abs(picture - before).mean())


def drawn(picture: np.ndarray | None) -> float:
    """The share of pixels unlike the most common colour (the background)."""
    if picture is None:
        return 0.0
    flat = picture.reshape(-1, 3)
    colours, counts = np.unique(flat // 8, axis=0, return_counts=True)
    return 1.0 - counts.max() / len(flat)


PLAY_BUTTON = "[...document.querySelectorAll('button')].find(x => x.textContent.trim() === 'Play')"
#: closes the notice viser shows in a browser without a GPU (software WebGL)
CLOSE_NOTICES = "document.querySelectorAll('[role=alert] button').forEach(b => b.click())"
SLIDER = "document.querySelector('[role=slider]')"


def until(condition, browser, timeout: float = 60.0) -> bool:
    """Lets the page run until ``condition()`` holds (True) or ``timeout`` seconds pass."""
    import time

    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if condition():
            return True
        browser.pump(0.2)
    return bool(condition())


def offsite(browser, *allowed: str) -> list[str]:
    return [u for u in browser.requests if not u.startswith(("data:", "blob:", *allowed))]


def test_the_page_draws_the_robots_and_follows_its_timeline_and_controls(browser):
    from masac.viewer.server import ViewerServer

    recs = [baseline_episode("pd-gravity", seconds=3.0), baseline_episode("pid-torque", seconds=3.0)]
    with ViewerServer(recs, port=0) as server:
        assert server.url.startswith("http://127.0.0.1:")
        browser.requests.clear()
        browser.goto(server.url)
        assert browser.wait_for(f"!!{PLAY_BUTTON}", timeout=120), "no Play button on the page"
        # the scene arrives over the websocket and renders
        assert until(lambda: drawn(canvas(browser)) > 0.05, browser, 120), "the canvas stays blank"
        browser.pump(2.0)
        first = canvas(browser)
        server.seek(250)
        assert until(lambda: changed(canvas(browser), first) > 0.5, browser, 120), (
            "the picture must change when the timeline moves"
        )
        # the Play button starts the timeline (the server sees the click and advances)
        server.seek(0)
        browser.pump(1.0)
        browser.evaluate(f"{PLAY_BUTTON}.click()")
        assert until(lambda: server.index > 0, browser), "Play must move the timeline"
        assert server.playing
        server.pause()
        # the timeline's slider answers the keyboard: five steps right of instant 10
        server.seek(10)
        assert browser.wait_for(f"{SLIDER}.getAttribute('aria-valuenow') === '10'", timeout=30)
        assert browser.evaluate(
            f"(() => {{ {SLIDER}.focus(); return document.activeElement === {SLIDER}; }})()"
        )
        for _ in range(5):
            browser.press("ArrowRight", "ArrowRight", 39)
        assert until(lambda: server.index == 15, browser), f"expected instant 15, got {server.index}"
        assert offsite(browser, server.url) == [], "the page loads nothing from outside the server"


def test_an_html_recording_plays_in_a_browser_without_masac(browser, tmp_path):
    r = masac(
        "render",
        "pd-gravity",
        "--format",
        "html",
        "--seconds",
        "2",
        "--out",
        tmp_path / "ep.html",
        cwd=tmp_path,
    )
    assert r.returncode == 0, r.stderr
    page = tmp_path / "ep.html"
    assert page.stat().st_size > 100_000  # the client and the recording, inline
    browser.requests.clear()
    browser.goto(page.as_uri())
    assert browser.wait_for("document.querySelectorAll('canvas').length > 0", timeout=120)
    assert until(lambda: drawn(canvas(browser)) > 0.05, browser, 120), "the canvas stays blank"
    first = canvas(browser)
    # the recording plays on its own
    assert until(lambda: changed(canvas(browser), first) > 0.2, browser, 60)
    assert offsite(browser, "file:") == []


def test_a_viser_recording_is_written(tmp_path):
    """viser's .viser file: the size of the payload, then the zstd stream of a msgpack header
    (the recording's length and messages) and the arrays."""
    zstandard = pytest.importorskip("zstandard")
    msgpack = pytest.importorskip("msgspec.msgpack")
    r = masac("render", "pid-torque", "--out", tmp_path / "ep.viser", "--seconds", "1", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("wrote "), r.stdout  # no banner of viser's
    data = (tmp_path / "ep.viser").read_bytes()
    size = int.from_bytes(data[:8], "little")
    inner = zstandard.ZstdDecompressor().decompressobj().decompress(data[8:])
    assert len(inner) == size
    header = msgpack.decode(inner[8 : 8 + int.from_bytes(inner[:8], "little")])
    assert abs(header["durationSeconds"] - 1.0) < 0.05  # one simulated second
    assert len(header["messages"]) > 100  # the scene, then the poses of every picture


# ----------------------------------------------------------------------------------------------
# mistakes on the command line


def test_command_line_mistakes_are_one_line(tmp_path):
    pytest.importorskip("viser")
    one_line_error(masac("view", "nope", cwd=tmp_path), "controllers", "nope", "pd-gravity")
    one_line_error(masac("view", "pd-gravity", "--perturb", "wobbly", cwd=tmp_path), "--perturb", "wobbly")
    one_line_error(masac("view", "pd-gravity", "--episode", "-1", cwd=tmp_path), "--episode", "-1")
    one_line_error(
        masac("render", "pd-gravity", "--format", "html", "--out", tmp_path / "x.gif", cwd=tmp_path),
        "--out",
        ".html",
    )
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        one_line_error(
            masac("view", "pd-gravity", "--port", port, cwd=tmp_path), "--port", f"{port} is in use"
        )


def test_controllers_of_other_robots_are_refused_side_by_side(tmp_path):
    pytest.importorskip("viser")
    import tomllib

    from masac.sim import robot_toml_text

    robot = tomllib.loads(default_robot_toml())
    robot["geometry"]["distal_radius"] = 0.09
    other = tmp_path / "other_robot.toml"
    other.write_text(robot_toml_text(robot))
    for name, kwargs in (("agile.pt", {}), ("other.pt", {"robot": str(other)})):
        env = env_for("masac", 1, **kwargs)
        make_controller("masac", env, seed=0, learning_starts=10).save(tmp_path / name)
    r = masac("view", tmp_path / "agile.pt", tmp_path / "other.pt", cwd=tmp_path)
    one_line_error(r, "controllers", "other.pt", "another robot")


# ----------------------------------------------------------------------------------------------
# masac train --view


def tiny_run():
    from masac.workflow.config import RunConfig

    return RunConfig.preset("default").with_overrides(
        [
            "training.steps=480",
            "training.envs=2",
            "training.log_interval=80",
            "training.eval_interval=160",
            "training.eval_episodes=1",
            "training.eval_episode_steps=40",
            "training.checkpoint_interval=0",
            "training.tensorboard=false",
            "learner.learning_starts=100",
            "learner.batch_size=32",
        ]
    )


def test_the_training_view_shows_each_evaluation_and_leaves_the_training_as_it_is(tmp_path):
    pytest.importorskip("viser")
    import torch
    from masac.viewer.live import TrainingView
    from masac.workflow import run as workflow

    config = tiny_run()
    plain = workflow.train(config, tmp_path / "plain")
    view = TrainingView(config.training.eval_seed, config.training.eval_episode_steps, port=0)
    try:
        assert view.server.scene is None  # nothing before the first evaluation
        viewed = workflow.train(config, tmp_path / "viewed", **view.hooks())
        assert view.steps == [160, 320, 480]
        (rec,) = view.server.recordings
        assert rec.label.endswith("at 480 steps") and rec.steps == 40
        # the episode shown is the evaluation's robot 0: its RMSE is that evaluation's (one robot)
        assert rec.rmse.sum() == pytest.approx(view.rmse[-1], rel=1e-12)
        assert view.server.scene.frames == 41
    finally:
        view.stop()
    # a run folder is a source of masac view: its model, beside a baseline on the same episode
    from masac.viewer.sources import model_path, record_sources

    assert model_path(str(tmp_path / "plain")).is_file()
    recs = record_sources([str(tmp_path / "plain"), "pd-gravity"], seconds=0.2)
    assert [r.steps for r in recs] == [20, 20] and recs[0].label.startswith(plain.name)
    np.testing.assert_array_equal(recs[0].theta_ref, recs[1].theta_ref)  # one episode
    untimed = [[{k: v for k, v in e.items() if k != "time"} for e in m.logs] for m in (plain, viewed)]
    np.testing.assert_equal(untimed[0], untimed[1])  # NaNs (no episode ended yet) equal too
    for a, b in zip(plain.actor.state_dict().values(), viewed.actor.state_dict().values(), strict=True):
        assert torch.equal(a, b)


def test_torques_colour_the_motors_and_size_their_arrows():
    pytest.importorskip("viser")
    from masac.viewer.scene import ROLE_COLOURS, torque_colour
    from masac.viewer.server import ViewerServer

    assert torque_colour(0.0) == ROLE_COLOURS["motor"]
    assert torque_colour(1.0) == torque_colour(3.0) == (230, 40, 30)  # +limit (and beyond)
    assert torque_colour(-1.0) == (30, 90, 230)
    rec = baseline_episode("pid-torque", seconds=0.5)
    k = int(np.argmax(np.abs(rec.torque).sum(axis=1)))
    with ViewerServer([rec], port=0) as server:
        server.seek(k)
        drawing = server.scene.motor_drawing(0)
    assert len(drawing) == 3
    fractions = rec.torque[k] / rec.torque_limit
    lengths = np.array([np.linalg.norm(arrow[1] - arrow[0]) for _, arrow in drawing])
    np.testing.assert_allclose(
        lengths / lengths.max(), np.abs(fractions) / np.abs(fractions).max(), rtol=1e-5
    )
    for (colour, _), f in zip(drawing, fractions, strict=True):
        assert colour == torque_colour(f)


def test_the_controllers_tuned_for_model_error_are_sources_too():
    from masac.training import BASELINE_LABELS, MODEL_ERROR_BASELINES
    from masac.viewer.sources import model_path, record_sources

    for name in MODEL_ERROR_BASELINES:
        assert model_path(name) is None
    recs = record_sources(["pd-gravity", "computed-torque-predictive"], perturb="delay", seconds=0.1)
    assert [r.label for r in recs] == [
        BASELINE_LABELS["pd-gravity"],
        BASELINE_LABELS["computed-torque-predictive"],
    ]
    np.testing.assert_array_equal(recs[0].theta_ref, recs[1].theta_ref)  # one episode
