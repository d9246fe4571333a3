"""What a reader needs is in the repository: every reference to the robot and task definition
points to ``docs/robot_and_task.md``, at a section that exists.

The definition used to live in a specification file outside the package; these tests fail if a
file refers to that file again (by its name or its section sign) or if a reference to the page
names a section the page does not have.
"""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "docs" / "robot_and_task.md"

#: Directories that are not the repository's own text (build outputs, environments, caches).
SKIP_DIRS = {".git", "target", ".venv", "__pycache__", ".pytest_cache", ".ruff_cache", "runs", "out"}

# Spelled in pieces so that this file does not match itself.
OLD = "SP" + "EC"
OLD_SECTION = re.compile(re.escape(OLD) + r"\s*§")
OLD_FILE = re.compile(r"[\w./-]*\b" + re.escape(OLD) + r"\.md\b")
OLD_WORD = re.compile(r"\b" + re.escape(OLD) + r"\b(?!\.md)")
#: ``robot_and_task.md §5``, ``robot_and_task.md §5-§7``, ``robot_and_task.md §1, §3 and §7.1``
PAGE_REF = re.compile(r"robot_and_task\.md[`\]\)]*\s*((?:§\s*\d+(?:\.\d+)*(?:\s*(?:-|–|,|/|and|or)\s*)?)+)")
SECTION = re.compile(r"§\s*(\d+(?:\.\d+)*)")
HEADING = re.compile(r"^(#{2,4}) (\d+(?:\.\d+)*)\.? ", re.M)


def repository_texts() -> list[tuple[Path, str]]:
    """Every text file of the repository outside build outputs, with its contents."""
    out = []
    stack = [ROOT]
    while stack:
        d = stack.pop()
        for p in sorted(d.iterdir()):
            if p.is_dir():
                if p.name not in SKIP_DIRS and not p.name.endswith(".egg-info"):
                    stack.append(p)
                continue
            if not p.is_file() or p.suffix in {".so", ".pyd", ".pt", ".eab", ".png", ".gif", ".mp4"}:
                continue
            data = p.read_bytes()
            if b"\0" in data[:8192]:
                continue
            try:
                out.append((p, data.decode("utf-8")))
            except UnicodeDecodeError:
                continue
    return out


def where(path: Path, text: str, pos: int) -> str:
    line = text.count("\n", 0, pos) + 1
    return f"{path.relative_to(ROOT)}:{line}: {text.splitlines()[line - 1].strip()[:100]}"


def sections() -> set[str]:
    return {m.group(2) for m in HEADING.finditer(PAGE.read_text())}


def test_the_page_exists_with_numbered_sections():
    nums = sections()
    top = sorted(int(n) for n in nums if "." not in n)
    assert top == list(range(1, len(top) + 1)) and len(top) >= 7, top
    for n in nums:
        if "." in n:
            parent, k = n.rsplit(".", 1)
            assert parent in nums, f"§{n} has no parent section"
            assert k == "1" or f"{parent}.{int(k) - 1}" in nums, f"§{n} follows no §{parent}.{int(k) - 1}"


def test_no_file_refers_to_the_old_specification():
    bad = []
    for path, text in repository_texts():
        for pattern in (OLD_SECTION, OLD_WORD):
            bad += [where(path, text, m.start()) for m in pattern.finditer(text)]
        for m in OLD_FILE.finditer(text):
            name = m.group(0)
            candidates = [ROOT / name.lstrip("./"), path.parent / name, ROOT / Path(name).name]
            if not any(c.is_file() for c in candidates):
                bad.append(where(path, text, m.start()) + f"  ({name} does not exist)")
    assert not bad, (
        "references to a specification that is not in the repository (point them "
        "to docs/robot_and_task.md):\n" + "\n".join(sorted(set(bad)))
    )


def test_every_reference_to_the_page_names_an_existing_section():
    known = sections()
    bad, seen = [], 0
    for path, text in repository_texts():
        if path == PAGE:
            # the page's own cross-references: every § it names
            refs = [(m.start(), m.group(1)) for m in SECTION.finditer(text)]
        else:
            refs = [(m.start(), s) for m in PAGE_REF.finditer(text) for s in SECTION.findall(m.group(1))]
        for pos, n in refs:
            seen += 1
            if n not in known:
                bad.append(where(path, text, pos) + f"  (no §{n})")
    assert seen > 50, f"found only {seen} references: is the pattern still right?"
    assert not bad, "references to sections docs/robot_and_task.md does not have:\n" + "\n".join(bad)


def test_the_robot_file_is_listed_key_by_key():
    robot = tomllib.loads((ROOT / "python" / "masac" / "robot.toml").read_text())
    text = PAGE.read_text()
    table = text[text.index("## 8. ") :]
    keys = [
        (f"[{section}] ", key) for section, value in robot.items() if isinstance(value, dict) for key in value
    ]
    keys += [("", key) for key, value in robot.items() if not isinstance(value, dict)]
    missing = [section + key for section, key in keys if f"`{key}`" not in table]
    assert not missing, f"robot.toml keys missing from §8 of docs/robot_and_task.md: {missing}"


def test_the_patterns_see_what_they_look_for():
    assert OLD_SECTION.search(OLD + " §4") and not OLD_SECTION.search("docs/robot_and_task.md §4")
    assert OLD_WORD.search(f"the {OLD}'s table") and not OLD_WORD.search(f"{OLD}.md")
    assert OLD_FILE.search(f"see {OLD}.md beside this file").group(0) == f"{OLD}.md"
    m = PAGE_REF.search("(docs/robot_and_task.md §1, §3 and §7.1), computed")
    assert SECTION.findall(m.group(1)) == ["1", "3", "7.1"]
    m = PAGE_REF.search("[robot_and_task.md §5-§7](robot_and_task.md)")
    assert SECTION.findall(m.group(1)) == ["5", "7"]
