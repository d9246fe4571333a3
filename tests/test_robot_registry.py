"""The bindings' robot registry as Python sees it: which robot a robot file describes
(``masac._native.robot_file_kind``, behind ``masac.robots.robot_kind``), by the file's top-level
``robot`` key or, in a file written before that key, by its keys as before."""

import pytest
from masac import _native
from masac.errors import ConfigError, InvalidValueError
from masac.robots import available_robots, make_batch, robot_file_text, robot_kind
from masac.robots.agile_eye.sim import AgileEyeSim


def _unmarked(name: str) -> str:
    """The shipped file of robot ``name`` without its ``robot`` key (a file of before the key)."""
    marked = f'\nrobot = "{name}"\n'
    text = robot_file_text(name)
    assert marked in text, f"the shipped file of {name} does not name its robot"
    return text.replace(marked, "\n")


def test_every_shipped_file_names_its_own_robot():
    assert sorted(available_robots()) == ["agile_eye", "delta"]
    for name in available_robots():
        assert _native.robot_file_kind(robot_file_text(name)) == name


def test_a_file_without_the_key_is_read_by_its_geometry():
    assert _native.robot_file_kind(_unmarked("delta")) == "delta"  # [geometry] has forearm_length
    assert _native.robot_file_kind(_unmarked("agile_eye")) == "agile_eye"
    assert _native.robot_file_kind('name = "mine"\n') == "agile_eye"


def test_the_key_decides_over_the_geometry(tmp_path):
    # A Delta file whose forearm key is misspelt is still a Delta's: its own parser names the key.
    text = robot_file_text("delta").replace("forearm_length", "forearm_lenght")
    assert _native.robot_file_kind(text) == "delta"
    path = tmp_path / "my_delta.toml"
    path.write_text(text)
    assert robot_kind(str(path)) == "delta"
    with pytest.raises(ConfigError, match="forearm_lenght"):
        make_batch(path)
    marked_eye = 'robot = "agile_eye"\n[geometry]\nforearm_length = 1.0\n'
    assert _native.robot_file_kind(marked_eye) == "agile_eye"


@pytest.mark.parametrize("robot", ["agile_eye", "delta"])
def test_a_robot_file_mistake_is_named_section_dot_key_on_every_robot(robot, tmp_path, capsys):
    from masac import cli

    good = robot_file_text(robot)
    unknown = good.replace("\ngravity = 9.81", "\ngravity = 9.81\ngravityy = 1.0", 1)
    missing = good.replace("\nphysics_dt = 0.001", "\n", 1)
    assert unknown != good and missing != good
    for text, key in ((unknown, "simulation.gravityy"), (missing, "simulation.physics_dt")):
        path = tmp_path / "mine.toml"
        path.write_text(text)
        with pytest.raises(ConfigError, match=f'key "{key}"'):
            make_batch(path)
        with pytest.raises(SystemExit) as exit_:
            cli.main(["train", "masac", "--robot", str(path), "--steps", "10"])
        assert exit_.value.code == 2
        (line,) = capsys.readouterr().err.splitlines()
        assert "argument --robot" in line and f'key "{key}"' in line


def test_an_unknown_robot_key_is_an_error_naming_robot_and_the_robots(tmp_path):
    text = robot_file_text("delta").replace('robot = "delta"', 'robot = "scara"')
    with pytest.raises(InvalidValueError, match='^robot: .*"scara"') as info:
        _native.robot_file_kind(text)
    assert all(f'"{name}"' in str(info.value) for name in available_robots()), info.value
    path = tmp_path / "scara.toml"
    path.write_text(text)
    with pytest.raises(InvalidValueError, match='^robot: .*"scara"'):
        robot_kind(str(path))
    with pytest.raises(InvalidValueError, match='^robot: .*"scara"'):
        make_batch(path)
    with pytest.raises(InvalidValueError, match="^robot: "):
        _native.robot_file_kind("robot = 3\n")


def test_text_that_is_not_toml_is_an_error_naming_robot():
    with pytest.raises(InvalidValueError, match="^robot: the robot file is not valid TOML"):
        _native.robot_file_kind("robot = \n[geometry")
    with pytest.raises(InvalidValueError, match="^robot: the robot file is not valid TOML"):
        robot_kind("name = \n[geometry\n")


def test_robot_kind_reads_paths_text_and_dicts_alike(tmp_path):
    for name in available_robots():
        path = tmp_path / f"{name}.toml"
        path.write_text(_unmarked(name))
        assert robot_kind(str(path)) == robot_kind(robot_file_text(name)) == name
    assert robot_kind({"robot": "delta", "name": "mine", "geometry": {"base_radius": 0.3}}) == "delta"


def test_a_file_of_another_robot_is_refused_by_the_agile_eye_class_naming_robot():
    # AgileEyeSim runs Agile Eye files only: a file whose key names another robot, or that robot's
    # own file, is refused before anything is built, and the error says which robot it describes.
    renamed = robot_file_text("agile_eye").replace('robot = "agile_eye"', 'robot = "delta"')
    for text in (renamed, robot_file_text("delta")):
        with pytest.raises(InvalidValueError, match="^robot: the file describes a delta, .*make_batch"):
            AgileEyeSim(robot=text)


def test_the_agile_eye_parser_refuses_a_file_naming_another_robot():
    # Read by the Agile Eye's own parser, the key says what went wrong.
    text = robot_file_text("agile_eye").replace('robot = "agile_eye"', 'robot = "delta"')
    with pytest.raises(ConfigError, match='"robot".*"delta"'):
        _native.RobotDynamics(text)


def test_the_batch_writes_its_robot_back_with_the_key():
    for name in available_robots():
        sim = make_batch(name, num_envs=1, seed=0, reference="home")
        assert sim.robot_toml.startswith(f'robot = "{name}"\n')
        assert _native.robot_file_kind(sim.robot_toml) == name
