"""``--robot NAME|FILE`` of demo, train, evaluate, reproduce, render, sweep and view: the robot of
the run configuration (``env.robot``) or of the baselines; a mistake is one line naming
--robot, exit code 2."""

from __future__ import annotations

import numpy as np
import pytest
from masac.cli import main
from masac.robots import available_robots, robot_file_text

COMMANDS = {
    "demo": ["demo"],
    "train": ["train", "sac"],
    "evaluate": ["evaluate"],
    "reproduce": ["reproduce"],
    "render": ["render", "pd-gravity"],
    "sweep": ["sweep"],
    "view": ["view", "pd-gravity"],
}


def _mistake(capsys, args) -> str:
    with pytest.raises(SystemExit) as exit_:
        main(args)
    assert exit_.value.code == 2
    (line,) = capsys.readouterr().err.splitlines()
    return line


@pytest.mark.parametrize("command", COMMANDS)
def test_an_unknown_robot_is_one_line_naming_robot_and_the_robots(capsys, tmp_path, command):
    line = _mistake(capsys, [*COMMANDS[command], "--robot", "deltaa"])
    assert f"masac {command}: error: argument --robot: unknown robot 'deltaa'" in line, line
    assert f"expected one of {', '.join(available_robots())} or a robot file" in line, line
    missing = str(tmp_path / "no_robot.toml")
    line = _mistake(capsys, [*COMMANDS[command], "--robot", missing])
    assert f"argument --robot: {missing}: no such file" in line, line
    line = _mistake(capsys, [*COMMANDS[command], "--robot", str(tmp_path)])
    assert f"argument --robot: {tmp_path} is not a file" in line, line


def test_robot_sets_the_run_configurations_env_robot(capsys, tmp_path):
    from masac.envs import AgileEyeBatchEnv
    from masac.workflow.config import RunConfig

    assert main(["train", "sac", "--robot", "agile_eye", "--print-config"]) == 0
    config = capsys.readouterr().out
    assert 'robot = "agile_eye"' in config
    path = tmp_path / "config.toml"
    path.write_text(config)
    assert RunConfig.load(path).env["robot"] == "agile_eye"
    # the Agile Eye by name is the package's own robot: the same episodes as by default
    named, default = AgileEyeBatchEnv(2, robot="agile_eye", seed=1), AgileEyeBatchEnv(2, seed=1)
    assert np.array_equal(named.reset(seed=3)[0], default.reset(seed=3)[0])
    # a robot file is recorded by its absolute path (the run folder's config names it from anywhere)
    robot_file = tmp_path / "my_eye.toml"
    robot_file.write_text(robot_file_text("agile_eye"))
    assert main(["train", "sac", "--robot", str(robot_file), "--print-config"]) == 0
    assert f'robot = "{robot_file.resolve()}"' in capsys.readouterr().out
    # a resumed run keeps its robot
    run = tmp_path / "run"
    run.mkdir()
    (run / "run.json").write_text("{}")
    line = _mistake(capsys, ["train", "--resume", str(run), "--robot", "delta"])
    assert "argument --robot: a resumed run keeps its configuration" in line, line


def test_a_model_runs_on_its_own_robot_and_robot_names_a_mismatch(capsys, tmp_path):
    from masac.training import env_for, make_controller

    model = make_controller("sac", env_for("sac", 1), seed=0, hidden=(16, 16))
    path = model.save(tmp_path / "sac.pt")
    for args in (["evaluate", str(path)], ["render", str(path), "--out", str(tmp_path / "e.gif")]):
        line = _mistake(capsys, [*args, "--robot", "delta"])
        assert "argument --robot: delta: the models were trained on the agile_eye" in line, line


def test_render_drives_the_named_robot(capsys, tmp_path):
    """A named controller on the Agile Eye by name draws the frames it draws by default; on the
    Delta it runs the Delta."""
    common = ["render", "pd-gravity", "--seconds", "0.3", "--fps", "10"]
    assert main([*common, "--out", str(tmp_path / "default.gif")]) == 0
    assert main([*common, "--robot", "agile_eye", "--out", str(tmp_path / "named.gif")]) == 0
    assert (tmp_path / "default.gif").read_bytes() == (tmp_path / "named.gif").read_bytes()
    assert main([*common, "--robot", "delta", "--out", str(tmp_path / "delta.gif")]) == 0
    assert (tmp_path / "delta.gif").read_bytes() != (tmp_path / "default.gif").read_bytes()
    capsys.readouterr()


def test_train_robot_delta(capsys, tmp_path):
    from masac.agents import MASAC

    tiny = ["--steps", "300", "--envs", "2", "--no-progress", "--out", str(tmp_path)]
    settings = ["--set", "training.tensorboard=false", "--set", "learner.hidden=[16, 16]"]
    settings += ["--set", "learner.learning_starts=100", "--set", "learner.batch_size=32"]
    assert main(["train", "sac", "--robot", "delta", *settings, *tiny]) == 0
    capsys.readouterr()
    model = MASAC.load(tmp_path / "sac_1" / "sac.pt", buffer=False)
    assert model.env.robot_name == "delta" and model.num_timesteps == 300
    assert 'robot = "delta"' in (tmp_path / "sac_1" / "config.toml").read_text()


def test_demo_on_the_delta_trains_and_tables_the_platform_in_mm(capsys, tmp_path):
    """masac demo --robot delta: MASAC-EA trained on the Delta, evaluated with the Delta's four
    baselines on the same episode; the tables give the platform's RMSE in mm and leave out the
    Agile Eye paper's Table I."""
    out = tmp_path / "demo"
    argv = ["demo", "--robot", "delta", "--steps", "400", "--episode-steps", "100", "--episodes", "1"]
    assert main([*argv, "--no-progress", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "platform (mm)" in printed and "paper:" not in printed
    table = (out / "rmse.md").read_text()
    assert "platform (mm)" in table.splitlines()[0]
    rows = [line for line in table.splitlines()[2:] if line.startswith("|")]
    assert len(rows) == 5 and "MASAC-EA" in rows[0] and "computed torque" in table
