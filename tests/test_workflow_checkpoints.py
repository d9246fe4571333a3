"""Checkpoints of a run and resuming it: every N steps and at the end, atomically; a stopped,
interrupted (Ctrl-C) or crashed run goes on from its last checkpoint exactly as if it had not
stopped (tiny networks and a few hundred steps)."""

from __future__ import annotations

import os
import signal

import pytest
import torch
from masac import cli
from masac.agents.masac import MASAC
from masac.workflow import checkpoints, resume, run_status, train
from masac.workflow.config import RunConfig

TINY = {
    "training": {
        "algo": "masac-ea",
        "steps": 240,
        "envs": 2,
        "log_interval": 30,
        "eval_interval": 60,
        "checkpoint_interval": 60,
        "eval_episodes": 2,
        "eval_episode_steps": 20,
        "tensorboard": False,
    },
    "learner": {
        "hidden": [16, 16],
        "batch_size": 32,
        "learning_starts": 50,
        "gradient_steps": 2,
        "assemble_every": 60,
        "buffer_size": 4_000,
    },
    "ea": {"tolerance": 0.05},
    "env": {"episode_steps": 40},
}


def _config(**training):
    d = {k: dict(v) for k, v in TINY.items()}
    d["training"].update(training)
    return RunConfig.from_dict(d)


def _tensors(m: MASAC) -> list[torch.Tensor]:
    out = [*m.actor.parameters(), *m.critic.parameters(), *m.critic_target.parameters(), m.log_alpha.detach()]
    for opt in (m.actor_opt, m.critic_opt, m.alpha_opt):
        for s in opt.state_dict()["state"].values():
            out += [v for v in s.values() if isinstance(v, torch.Tensor)]
    return out


def _assert_same(run_a, run_b) -> None:
    """Two finished run folders hold the same training, bit for bit."""
    a, b = MASAC.load(run_a / "masac-ea.pt"), MASAC.load(run_b / "masac-ea.pt")
    assert (a.num_timesteps, a.num_updates) == (b.num_timesteps, b.num_updates) == (240, a.num_updates)
    assert a.num_updates > 0
    for x, y in zip(_tensors(a), _tensors(b), strict=True):
        assert torch.equal(x, y)
    strip = [[{k: v for k, v in e.items() if k != "time"} for e in m.logs] for m in (a, b)]
    assert strip[0] == strip[1] and len(strip[0]) == 8
    assert (run_a / "evaluations.csv").read_text() == (run_b / "evaluations.csv").read_text()
    assert a.buffer.stats()["rows_assembled_total"] == b.buffer.stats()["rows_assembled_total"]


@pytest.fixture(scope="module")
def whole(tmp_path_factory):
    """An uninterrupted run of the tiny configuration."""
    d = tmp_path_factory.mktemp("whole")
    train(_config(), d)
    return d


def test_a_run_checkpoints_every_n_steps_and_at_the_end(tmp_path):
    seen = []
    train(_config(), tmp_path, on_checkpoint=lambda folder, info: seen.append((folder.name, info["status"])))
    assert seen == [
        ("step_000000000060", "running"),
        ("step_000000000120", "running"),
        ("step_000000000180", "running"),
        ("step_000000000240", "finished"),
    ]
    status = run_status(tmp_path)
    assert status["status"] == "finished" and status["timesteps"] == status["target"] == 240
    assert status["model"] == "masac-ea.pt"
    # older checkpoints are removed once the new one is in place; no temporary folder is left
    assert [p.name for p in (tmp_path / "checkpoints").iterdir()] == ["step_000000000240"]
    folder = checkpoints.latest_checkpoint(tmp_path)
    assert sorted(p.name for p in folder.iterdir()) == [
        "config.toml",
        "model.pt",
        "model.pt.buffer.eab",
        "state.json",
    ]


def test_a_stopped_run_resumes_bit_for_bit(tmp_path, whole):
    model = train(_config(), tmp_path, callback=lambda m: m.num_timesteps < 90)
    assert model.num_timesteps == 90
    status = run_status(tmp_path)
    assert status["status"] == "stopped" and status["checkpoint"] == "checkpoints/step_000000000090"
    assert not (tmp_path / "masac-ea.pt").exists()
    resume(tmp_path)
    assert run_status(tmp_path)["status"] == "finished"
    _assert_same(whole, tmp_path)


def test_ctrl_c_stops_at_the_next_log_entry_with_a_checkpoint_that_resumes_bit_for_bit(tmp_path, whole):
    before = signal.getsignal(signal.SIGINT)

    def press_ctrl_c(m):
        if m.num_timesteps == 120:
            os.kill(os.getpid(), signal.SIGINT)

    with pytest.raises(KeyboardInterrupt):
        train(_config(), tmp_path, callback=press_ctrl_c)
    assert signal.getsignal(signal.SIGINT) is before  # the caller's handler is back
    status = run_status(tmp_path)
    assert status["status"] == "interrupted" and status["timesteps"] == 120
    resume(tmp_path)
    _assert_same(whole, tmp_path)


def test_a_keyboard_interrupt_in_the_middle_leaves_a_resumable_run(tmp_path):
    def crash(m):
        if m.num_timesteps == 150:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train(_config(), tmp_path, callback=crash)
    status = run_status(tmp_path)
    assert status["status"] == "interrupted" and status["checkpoint"] == "checkpoints/step_000000000150"
    model = resume(tmp_path)
    assert model.num_timesteps == 240 and run_status(tmp_path)["status"] == "finished"


def test_a_crash_while_checkpointing_leaves_the_last_checkpoint(tmp_path, monkeypatch):
    real = MASAC.save

    def save_then_die(self, path, include_buffer=False):
        if self.num_timesteps == 120:
            real(self, path, include_buffer)
            raise OSError(28, "No space left on device")
        return real(self, path, include_buffer)

    monkeypatch.setattr(MASAC, "save", save_then_die)
    with pytest.raises(OSError, match="No space"):
        train(_config(), tmp_path)
    monkeypatch.setattr(MASAC, "save", real)
    status = run_status(tmp_path)
    assert status["checkpoint"] == "checkpoints/step_000000000060" and status["status"] == "running"
    assert [p.name for p in (tmp_path / "checkpoints").iterdir()] == ["step_000000000060"]
    assert resume(tmp_path).num_timesteps == 240


def test_masac_train_resume_finishes_the_run(tmp_path, capsys, whole):
    train(_config(), tmp_path, callback=lambda m: m.num_timesteps < 60)
    assert cli.main(["train", "--resume", str(tmp_path), "--no-progress"]) == 0
    assert "MASAC-EA: 240 steps" in capsys.readouterr().out
    _assert_same(whole, tmp_path)
    assert cli.main(["train", "--resume", str(tmp_path)]) == 0
    assert "the run has finished (240 steps)" in capsys.readouterr().out


def test_a_run_folder_that_holds_a_run_is_refused_unless_overwrite(tmp_path):
    from masac.errors import InvalidValueError

    train(_config(), tmp_path, callback=lambda m: False)  # stops at its first log entry
    state = (tmp_path / "run.json").read_bytes()
    with pytest.raises(
        InvalidValueError, match=r"^run_dir: .* holds a run already .*resume\(\).*overwrite=True"
    ):
        train(_config(), tmp_path)
    assert (tmp_path / "run.json").read_bytes() == state
    train(_config(), tmp_path, overwrite=True, callback=lambda m: m.num_timesteps < 60)
    assert run_status(tmp_path)["timesteps"] == 60


def test_resume_refuses_a_new_configuration(tmp_path, capsys):
    train(_config(), tmp_path, callback=lambda m: m.num_timesteps < 60)
    for option in (["--envs", "4"], ["--seed", "3"], ["--set", "learner.batch_size=16"]):
        with pytest.raises(SystemExit) as exit_:
            cli.main(["train", "--resume", str(tmp_path), *option])
        assert exit_.value.code == 2
        (line,) = capsys.readouterr().err.splitlines()
        assert f"argument {option[0]}" in line and "keeps its configuration" in line
    assert run_status(tmp_path)["timesteps"] == 60


def test_a_finished_run_trains_on_to_more_steps_bit_for_bit(tmp_path, whole):
    train(_config(steps=120), tmp_path)
    assert run_status(tmp_path)["status"] == "finished"
    # on to 240, stopped at 180 on the way: the new target is the run's from then on
    model = resume(tmp_path, steps=240, callback=lambda m: m.num_timesteps < 180)
    assert model.num_timesteps == 180
    status = run_status(tmp_path)
    assert (status["status"], status["target"]) == ("stopped", 240)
    assert RunConfig.load(tmp_path / "config.toml").training.steps == 240
    resume(tmp_path)
    assert run_status(tmp_path)["status"] == "finished"
    _assert_same(whole, tmp_path)  # the same as the run trained to 240 at once


def test_masac_train_resume_with_steps_trains_a_finished_run_on(tmp_path, capsys, whole):
    train(_config(steps=120), tmp_path)
    assert cli.main(["train", "--resume", str(tmp_path), "--steps", "240", "--print-config"]) == 0
    assert "steps = 240\n" in capsys.readouterr().out  # what it would go on in; nothing changed
    assert RunConfig.load(tmp_path / "config.toml").training.steps == 120
    assert cli.main(["train", "--resume", str(tmp_path), "--steps", "240", "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "goes on from step 120 to 240 (was 120)" in out and "MASAC-EA: 240 steps" in out
    _assert_same(whole, tmp_path)
    # the target reached: nothing more to do, with or without --steps
    assert cli.main(["train", "--resume", str(tmp_path), "--steps", "240"]) == 0
    assert "the run has finished (240 steps)" in capsys.readouterr().out


def test_resume_refuses_fewer_steps_than_the_run_has_trained(tmp_path, capsys):
    from masac.errors import InvalidValueError

    train(_config(), tmp_path, callback=lambda m: m.num_timesteps < 120)
    state = (tmp_path / "run.json").read_bytes()
    with pytest.raises(SystemExit) as exit_:
        cli.main(["train", "--resume", str(tmp_path), "--steps", "90"])
    assert exit_.value.code == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert "argument --steps" in line and "90 is fewer than the 120 steps" in line
    for bad in (0, -5, 2.5, "240", True):
        with pytest.raises(InvalidValueError, match=r"^steps: "):
            resume(tmp_path, steps=bad)
    assert (tmp_path / "run.json").read_bytes() == state  # nothing was touched
    assert RunConfig.load(tmp_path / "config.toml").training.steps == 240


def test_ctrl_c_in_masac_train_says_how_to_resume_with_exit_code_130(tmp_path, monkeypatch, capsys):
    from masac.workflow import logging as run_logging

    real = run_logging.RunLogger.entries
    pressed = []

    def press_ctrl_c(self, model):
        real(self, model)
        if model.num_timesteps == 60 and not pressed:
            pressed.append(True)
            os.kill(os.getpid(), signal.SIGINT)

    monkeypatch.setattr(run_logging.RunLogger, "entries", press_ctrl_c)
    _config().save(tmp_path / "tiny.toml")
    with pytest.raises(SystemExit) as exit_:
        cli.main(["train", "--config", str(tmp_path / "tiny.toml"), "--no-progress", "--out", str(tmp_path)])
    assert exit_.value.code == 130
    out = tmp_path / "masac-ea_1"  # the run's own folder under --out
    err = capsys.readouterr().err
    assert f"interrupted; resume with: masac train --resume {out}" in err.splitlines()[-1]
    assert run_status(out)["status"] == "interrupted" and run_status(out)["timesteps"] == 60


def test_a_failure_while_training_is_reported_as_itself_not_as_a_bad_argument(tmp_path, monkeypatch, capsys):
    """An error of the file system during the training (here: the evaluation's) is one line
    naming the file and what failed; it is no mistake in --out (which was made and written)
    nor in --resume (whose run folder loaded)."""
    import errno

    from masac.workflow import logging as run_logging

    def failing(self, model):
        raise OSError(errno.EIO, "Input/output error", "/dev/masac-sensor")

    _config().save(tmp_path / "tiny.toml")
    stopped = tmp_path / "stopped"
    train(_config(), stopped, callback=lambda m: m.num_timesteps < 30)  # before the first evaluation
    monkeypatch.setattr(run_logging.Evaluator, "__call__", failing)
    for args in (
        ["train", "--config", str(tmp_path / "tiny.toml"), "--out", str(tmp_path / "runs")],
        ["train", "--resume", str(stopped)],
    ):
        with pytest.raises(SystemExit) as exit_:
            cli.main([*args, "--no-progress"])
        assert exit_.value.code == 2
        (line,) = capsys.readouterr().err.splitlines()
        assert "/dev/masac-sensor: Input/output error" in line, line
        assert "argument" not in line, line
