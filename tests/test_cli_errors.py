"""The command line's answers to mistakes, through the console script: one line on stderr that
names the argument, exit code 2, nothing written; and help that is plain text for every option."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

MASAC_CLI = str(Path(sys.executable).with_name("masac"))
README = Path(__file__).resolve().parents[1] / "README.md"


def masac(*args, cwd):
    return subprocess.run([MASAC_CLI, *map(str, args)], capture_output=True, text=True, timeout=600, cwd=cwd)


MISTAKES = [
    (["render", "nope.pt"], "controller", "nope.pt"),
    (["evaluate", "nope.pt"], "models", "nope.pt"),
    (["evaluate", README], "models", "README.md"),
    (["render", README], "controller", "README.md"),
    (["evaluate", "."], "models", "not a file"),
    (["evaluate", "--no-baselines"], "models", "nothing to evaluate"),
    (["train", "sac", "--envs", "0"], "--envs", "0"),
    (["train", "sac", "--steps", "-1"], "--steps", "-1"),
    (["train", "sac", "--steps", "many"], "--steps", "many"),
    (["demo", "--steps", "0"], "--steps", "0"),
    (["train", "sac", "--gradient-steps", "0"], "--gradient-steps", "0"),
    (["train", "sac", "--episode-steps", "0"], "--episode-steps", "0"),
    (["train", "sac", "--seed", "-1"], "--seed", "-1"),
    (["train", "sac", "--target-entropy", "nan"], "--target-entropy", "nan"),
    (["train", "nope"], "algo", "nope"),
    (["train", "sac", "--out", "a_file"], "--out", "a_file"),
    (["evaluate", "--episodes", "0"], "--episodes", "0"),
    (["evaluate", "--eval-seed", "-5"], "--eval-seed", "-5"),
    (["reproduce", "--seeds", "0", "-1"], "--seeds", "-1"),
    (["reproduce", "--algos", "ppo"], "--algos", "ppo"),
    (["reproduce", "--address", "auto"], "--address", "add --ray"),
    (["reproduce", "--storage", "a_file", "--ray"], "--storage", "a_file"),
    (["reproduce", "--ray", "--algos", "sac", "sac"], "--algos", "given twice"),
    (["render", "pid-torque", "--out", "episode.txt"], "--out", "episode.txt"),
    (["render", "pid-torque", "--seconds", "0"], "--seconds", "0"),
    (["render", "pid-torque", "--fps", "0"], "--fps", "0"),
    (["kinematics", "--out", "a_file"], "--out", "a_file"),
    (["fly"], "COMMAND", "fly"),
    (["train", "sac", "--out", "a_file/runs"], "--out", "a_file"),
    (["render", "pid-torque", "--out", "a_file/e.gif"], "--out", "a_file"),
    (["train", "masac-ea", "--set", "learner.n_step=3"], "--set", "learner.n_step"),
    (["train", "masac", "--config", "fast", "--set", "learner.crossq=true"], "--set", "learner.crossq"),
    (["sweep", "--algos", "masac-ea", "--grid", "learner.n_step=1,3"], "--grid", "Experience Assembling"),
    (
        ["train", "masac-ea", "--set", "learner.assemble_every=0"],
        "--set",
        "assemble_every: expected an integer >= 1",
    ),
    (["train", "sac", "--set", "learner.batch_size=-4"], "--set", "batch_size: expected an integer >= 1"),
    (["sweep", "--grid", "learner.tau=0.01,2"], "--grid", "learner.tau: expected a number in (0, 1]"),
    (["sweep", "--set", "ea.tolerance=-1"], "--set", "ea.tolerance: must be positive"),
    (["sweep", "--resume", "--config", "fast"], "--config", "leave it out with --resume"),
    (["sweep", "--resume", "--set", "steps=5"], "--set", "leave it out with --resume"),
    (["sweep", "--resume", "--grid", "learner.gamma=0.9,0.99"], "--grid", "leave it out with --resume"),
    (["sweep", "--resume", "--algos", "sac"], "--algos", "leave it out with --resume"),
    (["sweep", "--resume", "--seeds", "1", "2"], "--seeds", "leave it out with --resume"),
    (["sweep", "--resume", "--name", "nope"], "--resume", "holds no Ray Tune experiment to resume"),
    (["reproduce", "--resume"], "--resume", "add --ray"),
    (["reproduce", "--ray", "--resume", "--steps", "5"], "--steps", "leave it out with --resume"),
    (["reproduce", "--ray", "--resume", "--set", "steps=5"], "--set", "leave it out with --resume"),
    (["reproduce", "--ray", "--resume", "--algos", "sac"], "--algos", "leave it out with --resume"),
    (["reproduce", "--ray", "--resume", "--storage", "nowhere"], "--resume", "nowhere: no such folder"),
    (["reproduce", "--set", "learner.tau=0"], "--set", "learner.tau: expected a number in (0, 1]"),
    (["demo", "--set", "learner.gradient_steps=0"], "--set", "learner.gradient_steps: expected an integer"),
    (["demo", "--config", "nope.toml"], "--config", "nope.toml"),
]


@pytest.mark.parametrize("args, argument, value", MISTAKES, ids=[" ".join(map(str, m[0])) for m in MISTAKES])
def test_a_mistake_is_one_line_naming_the_argument_and_exit_code_2(tmp_path, args, argument, value):
    (tmp_path / "a_file").write_text("not a folder")
    before = sorted(p.name for p in tmp_path.iterdir())
    run = masac(*args, cwd=tmp_path)
    assert run.returncode == 2, (run.returncode, run.stderr)
    lines = run.stderr.splitlines()
    assert len(lines) == 1, run.stderr
    assert f"argument {argument}" in lines[0] and value in lines[0], lines[0]
    assert "Traceback" not in run.stderr and run.stdout == ""
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # nothing written


@pytest.mark.skipif(not Path("/proc/self").is_dir(), reason="needs Linux's /proc, where no file can be made")
@pytest.mark.parametrize(
    "args",
    [
        ["render", "pid-torque", "--seconds", "0.05", "--out", "/proc/e.gif"],
        ["train", "sac", "--steps", "8", "--out", "/proc/masac_runs"],
    ],
    ids=["render", "train"],
)
def test_an_output_that_cannot_be_written_is_one_line_naming_it(tmp_path, args):
    """Found by the file system, not at parse time (even root cannot create files in /proc);
    train finds it before it trains."""
    run = masac(*args, cwd=tmp_path)
    assert run.returncode == 2, run.stderr
    (line,) = run.stderr.splitlines()
    assert "argument --out" in line and "/proc/" in line and "Traceback" not in line


def test_a_name_the_file_system_refuses_is_a_parse_error(tmp_path):
    run = masac("render", "pid-torque", "--out", "e" * 300 + ".gif", cwd=tmp_path)
    assert run.returncode == 2, run.stderr
    (line,) = run.stderr.splitlines()
    assert "argument --out" in line and "too long" in line


def _help_texts():
    """Every ``--help`` page: the command's and each subcommand's."""
    from masac.cli import build_parser

    parser = build_parser()
    (sub,) = [a for a in parser._actions if a.dest == "command"]
    return parser, sub.choices


def test_every_option_of_every_command_has_a_help_text():
    parser, commands = _help_texts()
    for name, p in [("masac", parser), *commands.items()]:
        for action in p._actions:
            if action.dest == "help":
                continue
            assert action.help and action.help.strip(), (name, action.dest)


def test_help_is_plain_text(tmp_path):
    _, commands = _help_texts()
    for args in [["--help"], *([c, "--help"] for c in commands)]:
        run = masac(*args, cwd=tmp_path)
        assert run.returncode == 0, run.stderr
        assert "usage: masac" in run.stdout
        assert "``" not in run.stdout and ":class:" not in run.stdout and ":func:" not in run.stdout, args


def test_the_module_docs_the_help_and_the_readme_name_every_preset(tmp_path):
    """``masac configs`` is described with its presets, all of them, wherever it is listed."""
    import os
    import re

    from masac import cli
    from masac.workflow.config import PRESETS

    def names(text: str) -> set[str]:
        return set(re.findall(r"[\w-]+", text))

    (doc_line,) = [
        line for line in cli.__doc__.split("\n\n")[1].split("  masac ") if line.startswith("configs")
    ]
    assert set(PRESETS) <= names(doc_line), doc_line
    wide = {**os.environ, "COLUMNS": "250"}  # argparse wraps at hyphens (fast-swept) otherwise
    for args in (["--help"], ["configs", "--help"]):
        run = subprocess.run(
            [MASAC_CLI, *args], capture_output=True, text=True, timeout=300, env=wide, cwd=tmp_path
        )
        assert run.returncode == 0, run.stderr
        (line,) = [line for line in run.stdout.splitlines() if "list the shipped run configurations" in line]
        assert set(PRESETS) <= names(line), line
    pages = [README, README.parent / "docs" / "workflow.md"]
    listed = [line for page in pages for line in page.read_text().splitlines() if "masac configs  " in line]
    assert len(listed) == 2
    for line in listed:
        assert set(PRESETS) <= names(line.split("#", 1)[1]), line


@pytest.mark.parametrize(
    "args",
    [["sweep", "--set", "steps=64"], ["reproduce", "--ray", "--algos", "sac", "--steps", "64"]],
    ids=["sweep", "reproduce --ray"],
)
def test_an_address_where_no_ray_cluster_runs_names_the_argument(tmp_path, monkeypatch, capsys, args):
    """``--address auto`` on a machine in no cluster: Ray says so when it tries to join (a TCP
    check cannot tell 'auto' in advance); the command names --address, in one line."""
    import ray
    from masac import cli

    def no_cluster(*args, **kwargs):
        raise ConnectionError("Could not find any running Ray instance.")

    monkeypatch.setattr(ray, "init", no_cluster)
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exit_:
        cli.main([*args, "--address", "auto"])
    assert exit_.value.code == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert "argument --address: no Ray cluster to join at 'auto'" in line, line
    assert "Could not find any running Ray instance" in line


@pytest.mark.parametrize("command", ["configs", "train", "evaluate", "kinematics"])
def test_an_unknown_option_is_named_by_the_command_it_was_given_to(command, capsys):
    # it was answered by the top-level parser: "masac: error: ... (see: masac --help)"
    from masac import cli

    with pytest.raises(SystemExit) as exit_:
        cli.main([command, "--bogus"])
    assert exit_.value.code == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert line.startswith(f"masac {command}: error: unrecognized arguments: --bogus"), line
    assert line.endswith(f"(see: masac {command} --help)"), line
