"""The Python examples of ``README.md`` and ``docs/*.md`` run, so they cannot rot.

Every fenced ``python`` block of those pages is one of two kinds:

* an **example**, executed here as written, in a temporary directory. The blocks of one page
  run one after the other in one namespace, as a reader pasting them into one session would
  (the README's simulator block uses the ``np`` its kinematics block imported). The only
  change made to any block is the training budget of the README's learner example (see
  :data:`BUDGETS`): it trains for 50,000 steps, which takes minutes; here it trains just
  past the default warm-up, so that gradient steps run, and the test then checks what the
  blocks claim (shapes, files) and runs the learner block's last comment with a small budget.
* a block that cannot run, marked by one of two HTML comments on the line before its fence.
  Its imports are executed (the names it shows exist), and every call whose arguments parse
  as a parameter list (``f(a=1, *, b=None)``) and whose callable the block names
  (``sim.reset`` after ``sim = AgileEyeSim(...)``) is checked against the real signature:

  - :data:`SIGNATURES`: every such call is the callable's whole parameter list, in order,
    with its defaults, keyword-only after the ``*``;
  - :data:`SKETCH` (a use with placeholder values): every keyword it passes exists.
"""

from __future__ import annotations

import ast
import inspect
import re
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]

#: the comments that mark a block as not run, on the line before its fence
SIGNATURES = "<!-- signatures: not run; tests/test_readme.py checks them against the code -->"
SKETCH = "<!-- sketch with placeholders: not run; tests/test_readme.py checks its imports and keywords -->"

BLOCK = re.compile(r"^(?P<before>[^\n]*)\n```python[^\n]*\n(?P<code>.*?)^```[ \t]*$", re.M | re.S)

#: The learner example's budget and the one it runs with here: the default warm-up of
#: ``MASACConfig.learning_starts`` (5,000) random steps, then 8 batch steps of the 8 robots
#: with ``gradient_steps`` (4) updates each.
BUDGETS = {"model.learn(50_000, progress_bar=True)": "model.learn(5_064, progress_bar=True)"}


def blocks(page: Path) -> list[tuple[int, str | None, str]]:
    """The page's ``python`` blocks as (line of the fence, its mark or None, code)."""
    text = page.read_text()
    out = []
    for m in BLOCK.finditer("\n" + text):
        line = text.count("\n", 0, m.start("code") - 1)
        mark = m.group("before").strip()
        out.append((line, mark if mark in (SIGNATURES, SKETCH) else None, m.group("code")))
    return out


def examples(page: Path) -> str:
    """The page's example blocks, in order, joined into one script."""
    return "\n".join(code for _, mark, code in blocks(page) if mark is None)


PAGES_WITH_EXAMPLES = [p for p in PAGES if examples(p).strip()]
NOT_RUN = [(p, line, mark, code) for p in PAGES for line, mark, code in blocks(p) if mark]


def test_the_pages_have_the_blocks_this_test_expects():
    """The block pattern finds the README's four examples and the docs' marked blocks."""
    assert [mark for _, mark, _ in blocks(ROOT / "README.md")] == [None, None, None, None]
    marked = {(p.name, line, mark) for p, line, mark, _ in NOT_RUN}
    assert marked >= {("simulator.md", 26, SIGNATURES), ("mujoco_model.md", 10, SKETCH)}
    for old in BUDGETS:
        assert examples(ROOT / "README.md").count(old) == 1, f"the README no longer has {old!r}"


@pytest.mark.parametrize("page", PAGES_WITH_EXAMPLES, ids=lambda p: p.name)
def test_the_examples_run(page, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code = examples(page)
    if page.name == "README.md":
        for old, new in BUDGETS.items():
            code = code.replace(old, new)
    namespace: dict = {"__name__": "__readme__"}
    exec(compile(code, str(page), "exec"), namespace)
    if page.name == "README.md":
        check_the_readme_claims(namespace, tmp_path)


def check_the_readme_claims(ns: dict, tmp_path: Path) -> None:
    """What the README's blocks say about their results, beyond running without an error."""
    from masac.agents import MASAC, MASACConfig
    from masac.sim import AgileEyeSim

    # the model-based block: holding torques of the pose, and a computed-torque run on the
    # payload robot (which carries a heavier platform than the nominal one)
    assert ns["tau_hold"].shape == (1, 3)
    assert 0 < ns["result"].rmse_sum < 0.05 and ns["result"].completed.all()
    held = AgileEyeSim(num_envs=1, bed=False, reference=False)
    held.reset(theta=ns["pose"])
    for _ in range(20):
        held.step(ns["dynamics"].gravity(held.theta))
    assert np.abs(held.theta - ns["pose"]).max() < 1e-6

    # simulator: 100 control periods of 16 robots, three motors each
    assert ns["theta"].shape == ns["thetadot"].shape == (100, 16, 3)
    assert np.isfinite(ns["theta"]).all()
    # learner: one action per robot and agent (limb), inside the action space
    env, model, actions = ns["env"], ns["model"], ns["actions"]
    assert model.num_timesteps == 5_064
    assert model.num_updates > 0
    assert actions.shape == (env.num_envs, env.num_agents, 1)
    assert np.isfinite(actions).all() and np.abs(actions).max() <= 1.0
    # save(include_buffer=True) wrote the model and its buffer
    assert (tmp_path / "masac_ea.pt").is_file()
    assert MASAC.buffer_path(tmp_path / "masac_ea.pt").is_file()
    # the last line's comment, run with a small budget: loading goes on from the saved step
    comment = '# MASAC.load("masac_ea.pt").learn(50_000, reset_num_timesteps=False) trains on'
    assert comment in (ROOT / "README.md").read_text()
    resumed = MASAC.load("masac_ea.pt").learn(16, reset_num_timesteps=False)
    assert resumed.num_timesteps == 5_064 + 16
    assert resumed.num_updates == model.num_updates + 2 * MASACConfig().gradient_steps


def calls(code: str) -> list[tuple[str, str]]:
    """Calls ``name(...)`` of a block whose argument text parses as a parameter list."""
    out = []
    for m in re.finditer(r"([A-Za-z_][\w.]*)\(", code):
        depth, i = 1, m.end()
        while depth and i < len(code):
            depth += {"(": 1, ")": -1}.get(code[i], 0)
            i += 1
        args = code[m.end() : i - 1]
        try:
            ast.parse(f"def f({args}): pass")
        except SyntaxError:
            continue
        out.append((m.group(1), args))
    return out


def resolve(name: str, namespace: dict, instances: dict):
    """The object a dotted name of a block means (``sim.reset`` with ``sim = AgileEyeSim(...)``:
    ``AgileEyeSim.reset``), or None."""
    head, *rest = name.split(".")
    obj = namespace.get(head, instances.get(head))
    for part in rest:
        obj = getattr(obj, part, None)
    return obj


@pytest.mark.parametrize("page, line, kind, code", NOT_RUN, ids=[f"{p.name}:{n}" for p, n, _, _ in NOT_RUN])
def test_the_blocks_not_run_match_the_code(page, line, kind, code, monkeypatch):
    monkeypatch.chdir(ROOT)
    monkeypatch.setattr(sys, "path", list(sys.path))
    namespace: dict = {}
    imports = [ln for ln in code.splitlines() if re.match(r"(import|from) \w", ln)]
    assert imports, f"{page.name}:{line}: the block imports nothing to check"
    exec("\n".join(imports), namespace)
    instances = {}
    for var, callee in re.findall(r"^(\w+) = ([\w.]+)\(", code, re.M):
        if isinstance(resolve(callee, namespace, instances), type):
            instances[var] = resolve(callee, namespace, instances)
    checked = 0
    for name, args in calls(code):
        obj = resolve(name, namespace, instances)
        if obj is None or not callable(obj):
            continue
        where = f"{page.name}:{line}: {name}({' '.join(args.split())})"
        real = {k: p for k, p in inspect.signature(obj).parameters.items() if k != "self"}
        shown = ast.parse(f"def f({args}): pass").body[0].args
        positional = shown.posonlyargs + shown.args
        kwonly = [a.arg for a in shown.kwonlyargs]
        defaults = dict(zip([a.arg for a in positional][::-1], shown.defaults[::-1], strict=False))
        defaults.update(zip(kwonly, shown.kw_defaults, strict=True))
        if kind == SIGNATURES:
            # every call is the callable's whole parameter list, with its defaults
            names = [a.arg for a in positional] + kwonly
            assert names == list(real), f"{where}: the parameters are {list(real)}"
            for k, p in real.items():
                shown_default = ast.literal_eval(defaults[k]) if k in defaults else p.empty
                assert p.default == shown_default, f"{where}: {k} defaults to {p.default!r}"
                assert (k in kwonly) == (p.kind is p.KEYWORD_ONLY), f"{where}: {k} keyword-only?"
        else:
            # a call with placeholder values: the keywords it passes exist
            for k in defaults:
                assert k in real or any(p.kind is p.VAR_KEYWORD for p in real.values()), (
                    f"{where}: no parameter {k!r}; the parameters are {list(real)}"
                )
        checked += 1
    assert checked, f"{page.name}:{line}: no call of the block was checked against the code"
