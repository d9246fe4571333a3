"""Run configurations: presets, TOML files, ``--set`` overrides, their errors, and
``masac train --config`` / ``--print-config`` / ``masac configs``."""

from __future__ import annotations

import dataclasses
import tomllib

import pytest
import torch
from masac import cli
from masac.agents.config import MASACConfig
from masac.agents.masac import MASAC
from masac.buffer import EAConfig
from masac.envs import AgileEyeBatchEnv
from masac.errors import ConfigError
from masac.workflow.config import PRESETS, RunConfig

TINY = {
    "training": {
        "algo": "masac",
        "steps": 160,
        "envs": 2,
        "log_interval": 40,
        "eval_interval": 80,
        "checkpoint_interval": 80,
        "eval_episodes": 2,
        "eval_episode_steps": 20,
        "tensorboard": False,
    },
    "learner": {"hidden": [16, 16], "batch_size": 32, "learning_starts": 40, "gradient_steps": 1},
    "env": {"episode_steps": 30},
}


def test_the_presets_hold_what_they_promise():
    paper = RunConfig.preset("paper")
    assert paper.learner["learning_rate"] == 3e-4 and paper.learner["gamma"] == 0.98
    assert paper.learner["hidden"] == (256, 256, 256, 256)
    assert paper.training.steps == 100 * 2_000 and paper.env["episode_steps"] == 2_000
    assert paper.env["observation"] == "paper"
    default = RunConfig.preset("default")
    assert MASACConfig(**default.learner) == MASACConfig()
    assert EAConfig(**default.ea) == EAConfig()
    fast = RunConfig.preset("fast")
    assert fast.training.algo == "masac-ea"
    assert fast.env["preview"] == 10 and fast.env["reward_target"] == "clean"
    recipe = MASACConfig(**fast.learner)
    assert (recipe.actor_prior, recipe.critic_layer_norm, recipe.gamma) == ("pd", True, 0.9)
    robust = RunConfig.preset("robust")
    assert MASACConfig(**robust.learner) == recipe
    assert {k: v for k, v in robust.env.items() if k not in ("randomize", "previous_action")} == {
        k: v for k, v in fast.env.items() if k not in ("randomize", "previous_action")
    }
    assert robust.env["randomize"] == "default" and robust.env["previous_action"] is True
    env = AgileEyeBatchEnv(2, **robust.env)
    assert env.randomized and env.previous_action
    swept = RunConfig.preset("fast-swept")  # the sweep's best point: only gamma and the rate differ
    assert swept.env == fast.env and swept.training == fast.training
    assert MASACConfig(**swept.learner) == dataclasses.replace(recipe, gamma=0.8, learning_rate=1e-3)
    residual = RunConfig.preset("robust-residual")  # robust's env on a model-based base, no EA
    assert residual.training.algo == "masac" and residual.training.steps == 90_000
    assert {**residual.env, "residual": None} == robust.env
    assert MASACConfig(**residual.learner).actor_prior is None
    env = AgileEyeBatchEnv(2, **residual.env)
    assert env.residual == "computed-torque-robust" and env.randomized
    exact = RunConfig.preset("preview-residual")  # fast's env, the reference fitted, on a model-based base
    assert exact.training.algo == "masac" and exact.learner == residual.learner
    assert exact.env == {
        **fast.env,
        "history": 10,
        "reference_features": "fit",
        "residual": "computed-torque-preview",
    }
    env = AgileEyeBatchEnv(2, **exact.env)
    assert env.residual == "computed-torque-preview" and len(env.preview) == 10 and len(env.history) == 10
    model_free = RunConfig.preset("pd-preview-residual")  # the same on the model-free PD, longer
    assert model_free.learner == exact.learner and model_free.training.steps == 600_000
    assert model_free.env == {**exact.env, "residual": "pd-torque-preview", "residual_scale": 0.15}
    assert AgileEyeBatchEnv(2, **model_free.env).residual == "pd-torque-preview"
    assert set(PRESETS) == {
        "paper",
        "default",
        "fast",
        "fast-swept",
        "robust",
        "robust-residual",
        "preview-residual",
        "pd-preview-residual",
    }


def test_a_residual_preset_runs_without_ea_and_refuses_it_in_one_line(capsys):
    # EA's settings are still checked for a learner that does not assemble
    with pytest.raises(ConfigError, match="^ea.tolerance"):
        RunConfig.preset("robust-residual").with_overrides(["ea.tolerance=0"])
    with pytest.raises(SystemExit) as exit_:
        cli.main(["train", "masac-ea", "--config", "robust-residual", "--print-config"])
    assert exit_.value.code == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert line.startswith("masac train: error: argument --config: ea: Experience Assembling relabels"), line


@pytest.mark.parametrize("name", list(PRESETS))
def test_a_written_configuration_reads_back_equal(name, tmp_path):
    c = RunConfig.preset(name).with_overrides(
        ["env.perturb={payload_mass = 0.05}", "learner.torch_threads=none", "learner.target_entropy=-2"]
    )
    c.save(tmp_path / "config.toml")
    back = RunConfig.load(tmp_path / "config.toml")
    assert back == c
    assert back.learner["torch_threads"] is None and back.env["perturb"] == {"payload_mass": 0.05}
    assert RunConfig.load(tmp_path) == c  # a run folder reads its config.toml


@pytest.mark.parametrize(
    "d, key",
    [
        ({"learner": {"lerning_rate": 1e-3}}, "learner.lerning_rate"),
        ({"learner": {"batch_size": 1.5}}, "learner.batch_size"),
        ({"learner": {"hidden": [16, "x"]}}, "learner.hidden[1]"),
        ({"learner": {"seed": 3}}, "learner.seed"),
        ({"ea": {"tolerance": "small"}}, "ea.tolerance"),
        ({"ea": {"reward": "l2"}}, "ea.reward"),
        ({"env": {"preview": True}}, "env.preview"),
        ({"env": {"preview": 1}}, "env.preview"),
        ({"env": {"agents": "single"}}, "env.agents"),
        ({"training": {"steps": 0}}, "training.steps"),
        ({"training": {"algo": "ppo"}}, "training.algo"),
        ({"training": {"eval_interval": 3_000}}, "training.eval_interval"),
        ({"optimizer": {}}, "optimizer"),
    ],
)
def test_an_unknown_key_or_a_wrong_type_is_an_error_naming_the_key(d, key):
    with pytest.raises(ConfigError, match=rf"^{key.replace('[', '.').replace(']', '.')}"):
        RunConfig.from_dict(d)


#: values out of their ranges, each with the start of its one-line error: the key and its range
OUT_OF_RANGE = [
    ("learner.assemble_every=0", "learner.assemble_every: expected an integer >= 1, got 0"),
    ("learner.batch_size=-4", "learner.batch_size: expected an integer >= 1, got -4"),
    ("learner.gradient_steps=0", "learner.gradient_steps: expected an integer >= 1, got 0"),
    ("learner.learning_starts=-1", "learner.learning_starts: expected an integer >= 0"),
    ("learner.learning_rate=0", "learner.learning_rate: expected a finite number > 0"),
    ("learner.learning_rate=-1e-3", "learner.learning_rate: expected a finite number > 0"),
    ("learner.tau=0", "learner.tau: expected a number in (0, 1]"),
    ("learner.tau=1.5", "learner.tau: expected a number in (0, 1]"),
    ("learner.gamma=1", "learner.gamma: expected a number in [0, 1)"),
    ("learner.init_alpha=0", "learner.init_alpha: expected a finite number > 0"),
    ("learner.buffer_size=100", "learner.buffer_size: expected at least batch_size (256) rows, got 100"),
    ("learner.hidden=[64, 0]", "learner.hidden: expected a non-empty list of positive ints"),
    ("learner.critic_hidden=[-1]", "learner.critic_hidden: expected a non-empty list of positive ints"),
    ("learner.torch_threads=0", "learner.torch_threads: expected None or an integer >= 1"),
    ("ea.tolerance=0", "ea.tolerance: must be positive and finite, got 0"),
    ("ea.max_assembled_share=1.0", "ea.max_assembled_share: must be in (0, 1)"),
    ("ea.batch_assembled_fraction=1.5", "ea.batch_assembled_fraction: must be in [0, 1]"),
    ("env.episode_steps=0", "env.episode_steps: expected an integer >= 1, got 0"),
    ("env.perturb={payload_mass=-1.0}", "env.perturb.payload_mass: must be finite and >= 0"),
    ("env.randomize={link_mass_scale=[1.2, 0.8]}", "env.randomize.link_mass_scale: must be [low, high]"),
    ("training.eval_interval=3000", "training.eval_interval: expected a multiple of training.log_interval"),
]


@pytest.mark.parametrize("override, error", OUT_OF_RANGE, ids=[o for o, _ in OUT_OF_RANGE])
def test_a_value_out_of_its_range_is_one_error_naming_the_key_and_its_range(override, error, capsys):
    """In Python (a ConfigError from the configuration's own check) and on the command line
    (one line naming --set, exit code 2), for every learner: EA's settings too, since a
    sweep may give a configuration any learner."""
    with pytest.raises(ConfigError) as raised:
        RunConfig.preset("default").with_overrides([override])
    assert str(raised.value).startswith(error), raised.value
    for algo in ("masac-ea", "sac"):
        with pytest.raises(SystemExit) as exit_:
            cli.main(["train", algo, "--set", override, "--print-config"])
        assert exit_.value.code == 2
        (line,) = capsys.readouterr().err.splitlines()
        assert line.startswith(f"masac train: error: argument --set: {error}"), line


def test_a_field_of_a_value_set_on_the_command_line_blames_the_set_not_another_option(capsys):
    # a mistake inside --set's value was blamed on the last option given (here --robot)
    with pytest.raises(SystemExit) as exit_:
        cli.main(
            [
                "train",
                "masac",
                "--robot",
                "delta",
                "--set",
                "env.randomize={payload_mass=[0.5, 0.1]}",
                "--print-config",
            ]
        )
    assert exit_.value.code == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert line.startswith("masac train: error: argument --set: env.randomize.payload_mass: must be"), line


def test_a_rule_between_two_keys_blames_the_one_the_command_line_changed(capsys):
    # the preset's eval_interval (10000) is no multiple of the log_interval --set gave:
    # the mistake was blamed on --config, which the user had not changed
    with pytest.raises(SystemExit) as exit_:
        cli.main(
            ["train", "masac", "--config", "fast", "--set", "training.log_interval=600", "--print-config"]
        )
    assert exit_.value.code == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert line.startswith(
        "masac train: error: argument --set: training.eval_interval: expected a multiple of training.log_interval (600)"
    ), line


def test_overrides_are_applied_together_then_checked():
    """A log interval and the evaluation interval that falls on it, in either order."""
    for overrides in (
        ["training.log_interval=250", "training.eval_interval=1000"],
        ["training.eval_interval=1000", "training.log_interval=250"],
    ):
        c = RunConfig.preset("default").with_overrides(overrides)
        assert (c.training.log_interval, c.training.eval_interval) == (250, 1000)
    # a later override of a key wins; the result is checked as a whole
    c = RunConfig.preset("default").with_overrides(["learner.batch_size=-4", "learner.batch_size=64"])
    assert c.learner["batch_size"] == 64
    with pytest.raises(ConfigError, match="^training.eval_interval: expected a multiple"):
        RunConfig.preset("default").with_overrides(["training.eval_interval=1000"])


def test_overrides_by_section_key_bare_key_and_text():
    c = RunConfig.preset("default").with_overrides(
        ["steps=1000", "learner.hidden=[32, 32]", "env.perturb=payload", "env.randomize=true"]
    )
    assert c.training.steps == 1000 and c.learner["hidden"] == (32, 32)
    assert c.env["perturb"] == "payload" and c.env["randomize"] is True
    with pytest.raises(ConfigError, match="^batch: unknown key"):
        RunConfig.preset("default").with_overrides(["eval_seed=1", "batch=2", "nope=3"])  # the first bad one
    with pytest.raises(ConfigError, match="^nope: unknown key"):
        RunConfig.preset("default").with_overrides(["nope=1"])
    with pytest.raises(ConfigError, match="^learner.gamma: expected a number"):
        RunConfig.preset("default").with_overrides(["learner.gamma=high"])


def test_the_new_levers_are_settings_of_a_run_and_build_what_they_say():
    c = RunConfig.preset("fast").with_overrides(
        [
            "env.history=4",
            "learner.crossq=true",
            "learner.critic_layer_norm=false",
            "learner.critic_hidden=[48, 40]",
        ]
    )
    assert c.env["history"] == 4 and c.learner["crossq"] is True and c.learner["critic_hidden"] == (48, 40)
    again = RunConfig.from_dict(tomllib.loads(c.to_toml()))  # a saved run file reads back the same
    assert again.env["history"] == 4 and again.learner["critic_hidden"] == (48, 40)
    env = c.make_env(num_envs=1, seed=0)
    assert env.reference_offsets == (*range(1, 11), 0, -1, -2, -3)
    model = c.make_model(env)
    assert model.config.crossq and [lin.weight.shape[-1] for lin in model.critic.q._linears] == [48, 40, 1]
    with pytest.raises(ConfigError, match="^env.history: expected an integer"):
        RunConfig.preset("fast").with_overrides(["env.history=2.5"])


def _tiny_file(tmp_path):
    c = RunConfig.from_dict(TINY)
    return c, c.save(tmp_path / "tiny.toml")


def test_print_config_shows_the_resolved_configuration(tmp_path, capsys):
    _, path = _tiny_file(tmp_path)
    code = cli.main(
        [
            "train",
            "sac",
            "--config",
            str(path),
            "--set",
            "learner.batch_size=64",
            "--steps",
            "80",
            "--print-config",
        ]
    )
    assert code == 0
    shown = RunConfig.from_dict(tomllib.loads(capsys.readouterr().out))
    assert shown.training.algo == "sac" and shown.training.steps == 80
    assert shown.learner["batch_size"] == 64 and shown.learner["hidden"] == (16, 16)
    assert not (tmp_path / "runs").exists()
    # --set and the options together: the options' keys checked with the --set values
    code = cli.main(
        ["train", "sac", "--set", "training.log_interval=250", "--set", "training.eval_interval=1000"]
        + ["--steps", "5000", "--print-config"]
    )
    assert code == 0
    shown = RunConfig.from_dict(tomllib.loads(capsys.readouterr().out))
    assert (shown.training.log_interval, shown.training.eval_interval, shown.training.steps) == (
        250,
        1000,
        5000,
    )


def test_masac_configs_lists_and_prints_the_presets(capsys):
    assert cli.main(["configs"]) == 0
    out = capsys.readouterr().out
    assert all(name in out for name in PRESETS)
    assert cli.main(["configs", "paper"]) == 0
    assert RunConfig.from_dict(tomllib.loads(capsys.readouterr().out)) == RunConfig.preset("paper")


def _weights(path):
    m = MASAC.load(path)
    return [*m.actor.parameters(), *m.critic.parameters(), m.log_alpha.detach()], m


def test_a_run_folder_saves_its_config_and_reruns_from_it(tmp_path, capsys):
    """Each run gets a fresh numbered folder under --out (the second run does not replace the
    first), which the command prints; a run folder's config.toml reruns it bit for bit."""
    _, path = _tiny_file(tmp_path)
    runs = tmp_path / "runs"
    (runs / "masac_7x").mkdir(parents=True)  # not a number: not a run of masac's numbering
    assert cli.main(["train", "--config", str(path), "--no-progress", "--out", str(runs)]) == 0
    first = runs / "masac_1"
    out = capsys.readouterr().out
    assert f"masac train: masac in the run folder {first}\n" in out and "MASAC: 160 steps" in out
    saved = RunConfig.load(first / "config.toml")
    assert saved == RunConfig.from_dict(TINY)
    before = {p.name: p.read_bytes() for p in first.iterdir() if p.is_file()}
    assert (
        cli.main(["train", "--config", str(first / "config.toml"), "--no-progress", "--out", str(runs)]) == 0
    )
    again = runs / "masac_2"
    assert f"in the run folder {again}\n" in capsys.readouterr().out
    assert {p.name: p.read_bytes() for p in first.iterdir() if p.is_file()} == before  # untouched
    (a, ma), (b, mb) = _weights(first / "masac.pt"), _weights(again / "masac.pt")
    assert ma.num_timesteps == mb.num_timesteps == 160 and ma.num_updates > 0
    assert all(torch.equal(x, y) for x, y in zip(a, b, strict=True))
    assert sorted(p.name for p in runs.iterdir()) == ["masac_1", "masac_2", "masac_7x"]


MISTAKES = [
    (["train", "--config", "nope.toml"], "--config", "nope.toml"),
    (["train", "--config", "bad.toml"], "--config", "learner.lerning_rate"),
    (["train", "--config", "broken.toml"], "--config", "not a TOML file"),
    (["train", "sac", "--set", "learner.lerning_rate=1"], "--set", "learner.lerning_rate"),
    (["train", "sac", "--set", "learner.batch_size=1.5"], "--set", "learner.batch_size"),
    (["train", "sac", "--set", "steps"], "--set", "KEY=VALUE"),
    (["train", "sac", "--set", "env.preview=1"], "--set", "preview"),
    (
        ["train", "sac", "--episode-steps", "1", "--set", "training.eval_episode_steps=0"],
        "--set",
        "eval_episode_steps",
    ),
    (["train"], "algo", "name a learner"),
    (["train", "--resume", "nowhere"], "--resume", "nowhere"),
    (["train", "--resume", "."], "--resume", "run.json"),
    (["configs", "nope"], "name", "nope"),
]


@pytest.mark.parametrize("args, argument, value", MISTAKES, ids=[" ".join(m[0]) for m in MISTAKES])
def test_a_configuration_mistake_is_one_line_naming_the_argument(
    tmp_path, monkeypatch, capsys, args, argument, value
):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "bad.toml").write_text("[learner]\nlerning_rate = 1e-3\n")
    (tmp_path / "broken.toml").write_text("[learner\n")
    before = sorted(p.name for p in tmp_path.iterdir())
    with pytest.raises(SystemExit) as exit_:
        cli.main(args)
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    (line,) = err.splitlines()
    assert f"argument {argument}" in line and value in line, line
    assert sorted(p.name for p in tmp_path.iterdir()) == before
