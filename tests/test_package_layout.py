"""The Python package's layout: code shared by every robot at the top of ``python/masac``, each
robot's own code in its folder under ``python/masac/robots`` (``masac.robots.agile_eye``,
``masac.robots.delta``).

Pinned here:

- the Agile Eye's older module names (``masac.sim``, ``masac.kinematics``, ``masac.dynamics``,
  ``masac.bodies.body_shapes``) give the moved modules' very same objects, so ``isinstance``,
  pickles and identity checks of existing code agree with the package's own; the private
  helpers older code imports by those names are there too;
- importing a robot's folder imports no torch (the simulators, kinematics and dynamics are
  NumPy over the Rust core, and stay cheap to import);
- no module of the package imports those older names (the package imports the new ones; the
  older names are for users' code);
- every robot of :func:`masac.robots.available_robots` has its folder, a package that names it.
"""

from __future__ import annotations

import ast
import importlib
import pickle
import subprocess
import sys
import types
from pathlib import Path

import masac
import masac.bodies
import masac.dynamics
import masac.kinematics
import masac.robots.agile_eye
import masac.robots.agile_eye.bodies
import masac.robots.agile_eye.dynamics
import masac.robots.agile_eye.kinematics
import masac.robots.agile_eye.sim
import masac.sim
import pytest
from masac.robots import available_robots

PACKAGE = Path(masac.__file__).resolve().parent

#: The older module names of the Agile Eye's modules and the modules they stand for.
OLDER_NAMES = {
    "masac.sim": "masac.robots.agile_eye.sim",
    "masac.kinematics": "masac.robots.agile_eye.kinematics",
    "masac.dynamics": "masac.robots.agile_eye.dynamics",
}


def _defined_names(module: types.ModuleType) -> set[str]:
    """The public names ``module`` defines or holds as data (not the modules and the typing
    helpers it imports)."""
    out = set()
    for name, value in vars(module).items():
        if name.startswith("_") or isinstance(value, types.ModuleType):
            continue
        if getattr(value, "__module__", module.__name__) not in (module.__name__, "builtins"):
            continue  # imported from elsewhere (a class of masac.errors, typing's Any, ...)
        out.add(name)
    return out


@pytest.mark.parametrize("old, new", OLDER_NAMES.items())
def test_an_older_name_gives_the_moved_modules_very_objects(old, new):
    alias, moved = importlib.import_module(old), importlib.import_module(new)
    assert alias.__all__ == moved.__all__
    public = _defined_names(moved) | set(moved.__all__)
    assert public, new
    missing = sorted(n for n in public if not hasattr(alias, n))
    assert not missing, f"{old} lacks {missing} of {new}"
    for name in public:
        assert getattr(alias, name) is getattr(moved, name), f"{old}.{name}"
    # whatever else the older name holds (private helpers of older code) is the moved module's too
    for name, value in vars(alias).items():
        if not name.startswith("__"):
            assert value is getattr(moved, name), f"{old}.{name}"


def test_the_names_existing_code_uses_are_the_same_objects():
    from masac.robots import arguments
    from masac.robots.agile_eye import bodies, dynamics, kinematics, sim

    assert masac.sim.AgileEyeSim is sim.AgileEyeSim is masac.robots.agile_eye.AgileEyeSim
    assert masac.sim.PERTURBATION_PRESETS is sim.PERTURBATION_PRESETS
    assert masac.sim.load_robot is sim.load_robot and masac.sim.default_robot_toml is sim.default_robot_toml
    # the helpers older code imported from masac.sim, now shared by every robot's simulator
    for name in ("robot_toml_text", "reset_targets", "_options_text", "_seed_u64"):
        assert getattr(masac.sim, name) is getattr(arguments, name), name
    assert masac.kinematics.ik is kinematics.ik and masac.kinematics.CAM is kinematics.CAM
    assert masac.kinematics._working_mode is kinematics._working_mode
    assert masac.dynamics.RobotModel is dynamics.RobotModel is masac.robots.agile_eye.RobotModel
    assert masac.dynamics.gravity is dynamics.gravity and masac.dynamics._nominal is dynamics._nominal
    assert masac.bodies.body_shapes is bodies.body_shapes
    from masac import dynamics as by_attribute
    from masac import kinematics as kin

    assert kin is masac.kinematics and by_attribute is masac.dynamics


def test_isinstance_and_pickles_agree_under_either_name():
    sim = masac.sim.AgileEyeSim(num_envs=1, seed=0)
    assert isinstance(sim, masac.robots.agile_eye.sim.AgileEyeSim)
    # pickles name the class by its module; either name loads the same class
    assert masac.sim.AgileEyeSim.__module__ == "masac.robots.agile_eye.sim"
    assert pickle.loads(pickle.dumps(masac.sim.AgileEyeSim)) is masac.robots.agile_eye.sim.AgileEyeSim
    assert pickle.loads(pickle.dumps(masac.dynamics.RobotModel)) is masac.robots.agile_eye.dynamics.RobotModel
    shape = masac.bodies.body_shapes(sim.robot_toml)["platform"][0]
    back = pickle.loads(pickle.dumps(shape))
    assert type(back) is masac.robots.agile_eye.bodies.Shape is masac.bodies.Shape
    assert (back.kind, back.role, back.points.tolist()) == (shape.kind, shape.role, shape.points.tolist())


def test_a_robots_folder_imports_no_torch():
    code = (
        "import sys\n"
        "import masac.robots.agile_eye, masac.robots.delta, masac.sim, masac.kinematics, masac.dynamics\n"
        "masac.robots.agile_eye.AgileEyeSim(num_envs=1, seed=0)\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] == 'torch'))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout


def test_python_m_masac_sim_runs_the_moved_modules_command_line():
    out = subprocess.run(
        [sys.executable, "-W", "error::RuntimeWarning", "-m", "masac.sim", "--help"],
        capture_output=True,
        text=True,
    )
    assert out.returncode == 0, out.stderr
    assert "python -m masac.sim" in out.stdout and "--plot" in out.stdout


def _imported_modules(source: str, module: str) -> list[tuple[int, str]]:
    """``(line, dotted name)`` of every module and name the code ``source`` of the module named
    ``module`` imports, at any depth (inside functions too), relative imports made absolute
    (``from masac import sim`` and ``from .. import sim`` in ``masac.cli.x`` give
    ``masac.sim``)."""
    out = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            out.extend((node.lineno, a.name) for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parent = module.split(".")[: -node.level]
                base = ".".join(parent + ([node.module] if node.module else []))
            out.append((node.lineno, base))
            out.extend((node.lineno, f"{base}.{a.name}") for a in node.names)
    return out


def _module_name(path: Path) -> str:
    """The dotted name of the package's file ``path`` (a package's ``__init__.py``: the name of
    a module inside it, so that ``from . import x`` resolves as Python does)."""
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts)


def _uses_an_older_name(name: str) -> bool:
    return (
        name in OLDER_NAMES
        or name == "masac.bodies.body_shapes"
        or name.startswith(tuple(f"{o}." for o in OLDER_NAMES))
    )


def test_the_package_imports_no_older_name():
    alias_files = {PACKAGE / f"{name.split('.')[1]}.py" for name in OLDER_NAMES}
    found = []
    for path in sorted(PACKAGE.rglob("*.py")):
        if path in alias_files:
            continue
        for line, name in _imported_modules(path.read_text(), _module_name(path)):
            if _uses_an_older_name(name):
                found.append(f"{path.relative_to(PACKAGE.parent)}:{line}: {name}")
    assert not found, "the package imports older names (import masac.robots.agile_eye...):\n" + "\n".join(
        found
    )


@pytest.mark.parametrize(
    "code",
    [
        "import masac.sim",
        "import masac.kinematics as kin",
        "from masac.sim import AgileEyeSim",
        "from masac import kinematics as kin",
        "from .. import dynamics",
        "from ..bodies import body_shapes",
        "def f():\n    from masac.sim import robot_toml_text",
        "def robot_kind():\n    import masac.dynamics",
    ],
)
def test_the_scan_sees_every_form_of_import(code):
    # as a module of masac.cli would write it
    assert any(_uses_an_older_name(n) for _, n in _imported_modules(code, "masac.cli.some_command"))


def test_the_scan_lets_the_new_names_through():
    code = "from masac.robots.agile_eye import kinematics\nfrom masac.bodies import Shape\nimport masac.simulation"
    assert not any(_uses_an_older_name(n) for _, n in _imported_modules(code, "masac.cli.some_command"))


@pytest.mark.parametrize("robot", available_robots())
def test_every_robot_has_its_folder(robot):
    folder = PACKAGE / "robots" / robot
    assert (folder / "__init__.py").is_file(), f"python/masac/robots/{robot}/__init__.py"
    module = importlib.import_module(f"masac.robots.{robot}")
    assert Path(module.__file__) == folder / "__init__.py"
    assert module.ROBOT == robot
    assert module.__doc__ and len(module.__doc__.split()) > 40  # says what the robot is
    for name in module.__all__:
        assert hasattr(module, name), f"masac.robots.{robot}.{name}"


def test_the_delta_folder_builds_the_delta_only():
    from masac.errors import InvalidValueError
    from masac.robots import delta, robot_file_text

    assert delta.robot_file_text() == robot_file_text("delta")
    sim = delta.make_batch(num_envs=2, reference="adept", seed=3)
    assert (sim.robot_name, sim.num_envs, sim.reference) == ("delta", 2, "adept")
    with pytest.raises(InvalidValueError, match="robot"):
        delta.make_batch(robot="agile_eye")


def test_the_robot_file_stays_where_the_rust_core_and_the_wheel_read_it():
    root = PACKAGE.parent.parent
    assert masac.robots.agile_eye.sim.ROBOT_FILE == (PACKAGE / "robot.toml").resolve()
    assert (
        'include_str!("../../../python/masac/robot.toml")'
        in (root / "crates" / "agile_eye_sim" / "src" / "robot.rs").read_text()
    )
    assert 'path = "python/masac/robot.toml"' in (root / "pyproject.toml").read_text()


def test_the_suite_collects_under_the_pytest_command_too():
    # a test module that imports another's helpers (`from tests.test_learner_update import
    # ...`) must collect under the `pytest` command, not only under `python -m pytest` (which
    # puts the working directory on sys.path); it failed before pyproject.toml named the root
    root = Path(__file__).resolve().parents[1]
    pytest_command = Path(sys.executable).with_name("pytest")
    if not pytest_command.exists():
        pytest.skip(f"no pytest command beside {sys.executable}")
    done = subprocess.run(
        [str(pytest_command), "-q", "--collect-only", "tests/test_native_mlp.py"],
        cwd=root,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    assert "error" not in done.stdout.splitlines()[-1]
