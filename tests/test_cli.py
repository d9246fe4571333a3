"""The command line end to end: the main job on a tiny budget, rendering, kinematics."""

from __future__ import annotations

from masac.cli import main


def test_demo_trains_evaluates_prints_and_writes_plots(tmp_path, capsys):
    assert main(["demo", "--steps", "1200", "--episodes", "1", "--out", str(tmp_path), "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "MASAC-EA (torque)" in out and "PID (velocity)" in out and "paper: MASAC-EA" in out
    for name in ["rmse.md", "rmse.csv", "rmse.png", "training.png", "masac-ea.pt",
                 "tracking_masac_ea__torque.png"]:
        assert (tmp_path / name).stat().st_size > 0, name


def test_render_writes_a_gif_of_a_pid_episode(tmp_path):
    path = tmp_path / "ep.gif"
    assert main(["render", "pid-torque", "--seconds", "0.5", "--out", str(path)]) == 0
    assert path.stat().st_size > 1000


def test_kinematics_command_writes_its_plot(tmp_path):
    assert main(["kinematics", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "kinematics_demo.png").stat().st_size > 1000
