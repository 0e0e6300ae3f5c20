"""The documentation stays true to the code: every ``model §n`` citation names a section
of docs/model.md, every module, test and file path written in the docs exists, the
README's Layout table lists exactly the code's modules, and no internal-notes name leaks
into what users read.

Scanned: ``model §n`` citations in uuvnet/, docs/, README.md, scenarios/, tools/ and
tests/; paths and dotted module names in docs/ and README.md; file paths in uuvnet/
docstrings and comments. The negative controls plant, in a copy of the tree, a citation
of §11, a missing path, a missing module and attribute, a missing test node, the
forbidden name, a section heading removed, and a module dropped from the Layout table.
"""

from __future__ import annotations

import ast
import fnmatch
import re
import shutil
from functools import cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

#: The sections of docs/model.md, in order (code and docs cite them by number).
SECTIONS = {
    1: "World and frames",
    2: "Sensors and signal model",
    3: "Thresholds",
    4: "Motion and control",
    5: "Acoustic channel",
    6: "Algorithm 1 (distributed BFS tree)",
    7: "Algorithm 2 (rendezvous)",
    8: "Faults and dynamic events",
    9: "The paper's scenarios",
    10: "Per-run results",
}
#: Where citations may appear, and which of those places are user docs (paths checked).
CITING = ("uuvnet", "docs", "scenarios", "tools", "tests", "README.md")
DOCS = ("docs", "README.md")
SUFFIXES = {".py", ".md", ".toml"}
#: The internal notes' name, built so that this file does not contain it.
FORBIDDEN = "SP" + "EC"
FORBIDDEN_WORD = re.compile(rf"\b{FORBIDDEN}\b")  # the word, not SPECIAL
THIS = Path(__file__).resolve().relative_to(ROOT).as_posix()  # holds planted examples
#: Example names that stand for the user's own files, not files of this repository.
PLACEHOLDERS = {"scenarios/x.toml"}
#: Dotted names that are not modules: the entry-point group of channel plug-ins.
NOT_MODULES = {"uuvnet.channel"}

# "model §3", "model §2-3", "model §1, 2, 4", "docs/model.md §9", "`docs/model.md` §6-7"
CITATION = re.compile(r"model(?:\.md`?)?\s*§\s*(\d+(?:\s*(?:-|–|,|and)\s*\d+)*)")
HEADING = re.compile(r"^## §(\d+) (.+)$", re.M)
FILE_PATH = re.compile(
    r"(?<![\w/.-])((?:uuvnet|tests|tools|docs|scenarios)/[\w/.-]*\w\.(?:py|md|toml|obj))"
    r"(?:::(\w[\w*]*))?"
)
DOTTED = re.compile(r"(?<![\w/.])(uuvnet(?:\.[A-Za-z_]\w*)+)")


def files(root: Path, places: tuple[str, ...]) -> list[Path]:
    out: list[Path] = []
    for place in places:
        p = root / place
        if p.is_file():
            out.append(p)
        elif p.is_dir():
            out += sorted(
                f for f in p.rglob("*")
                if f.suffix in SUFFIXES and "__pycache__" not in f.parts
                and f.relative_to(root).as_posix() != THIS
            )  # fmt: skip
    return out


def cited_sections(text: str) -> list[tuple[int, int]]:
    """(line number, section) of every model citation; ranges and lists expanded."""
    found = []
    for m in CITATION.finditer(text):
        line = text.count("\n", 0, m.start()) + 1
        for part in re.split(r"\s*(?:,|and)\s*", m.group(1)):
            bounds = re.split(r"\s*[-–]\s*", part)
            found += [(line, n) for n in range(int(bounds[0]), int(bounds[-1]) + 1)]
    return found


def model_sections(root: Path) -> dict[int, str]:
    return {int(n): t.strip() for n, t in HEADING.findall((root / "docs/model.md").read_text())}


@cache
def _defined_names(path: Path) -> frozenset[str]:
    """Top-level names a module defines or imports (what ``module.name`` may refer to)."""
    names: set[str] = set()
    for node in ast.parse(path.read_text()).body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            names.add(node.name)
        elif isinstance(node, (ast.Assign, ast.AnnAssign)):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            names |= {t.id for t in targets if isinstance(t, ast.Name)}
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            names |= {(a.asname or a.name).split(".")[0] for a in node.names}
    return frozenset(names)


def dotted_problem(root: Path, dotted: str) -> str | None:
    """None if ``uuvnet.a.b[.Name]`` is a module (or package), optionally followed by a
    name that module defines; otherwise what is wrong."""
    parts = dotted.split(".")
    for k in range(len(parts), 0, -1):
        base = root.joinpath(*parts[:k])
        module = base.with_suffix(".py") if base.with_suffix(".py").is_file() else None
        if module is None and (base / "__init__.py").is_file():
            module = base / "__init__.py"
        if module is None:
            continue
        rest = parts[k:]
        if not rest:
            return None
        if rest[0] in _defined_names(module):
            return None
        return f"{'.'.join(parts[:k])} defines no {rest[0]!r}"
    return "no such module"


def path_problem(root: Path, path: str, node: str | None) -> str | None:
    if path in PLACEHOLDERS:
        return None
    target = root / path
    if not target.is_file():
        return "no such file"
    if node is not None and path.endswith(".py"):
        defs = re.findall(r"^\s*(?:async\s+)?def (\w+)", target.read_text(), flags=re.M)
        if not fnmatch.filter(defs, node):
            return f"no test {node!r} in it"
    return None


def layout_problems(root: Path) -> list[str]:
    """The README's Layout table lists each package's modules, exactly those in the code."""
    text = (root / "README.md").read_text()
    table = text[text.index("## Layout") :].split("\n## ", 1)[0]
    rows = re.findall(r"^\| `(uuvnet\.\w+)` \| (.+) \|$", table, flags=re.M)
    out = []
    packages = sorted(p.name for p in (root / "uuvnet").iterdir() if (p / "__init__.py").is_file())
    if sorted(name.split(".")[1] for name, _ in rows) != packages:
        out.append(f"README.md Layout: packages {[n for n, _ in rows]} != {packages}")
    for name, cell in rows:
        pkg = root / "uuvnet" / name.split(".")[1]
        listed = {m for m in re.findall(r"`([a-z_]+)`", cell)}
        actual = {p.stem for p in pkg.glob("*.py") if p.stem != "__init__"}
        actual |= {p.name for p in pkg.iterdir() if (p / "__init__.py").is_file()}
        if listed != actual:
            out.append(
                f"README.md Layout: {name} lists {sorted(listed)}, the code has {sorted(actual)}"
            )
    return out


def problems(root: Path) -> list[str]:
    """Everything wrong in the tree at ``root``, one line each (empty when all is well)."""
    out: list[str] = []
    sections = model_sections(root)
    for f in files(root, CITING):
        text = f.read_text()
        rel = f.relative_to(root)
        for line, n in cited_sections(text):
            if n not in sections:
                out.append(f"{rel}:{line}: cites model §{n}, which docs/model.md does not have")
        for k, line_text in enumerate(text.splitlines(), 1):
            if FORBIDDEN_WORD.search(line_text):
                out.append(f"{rel}:{k}: mentions {FORBIDDEN} (cite docs/model.md §n instead)")
        is_doc = rel.parts[0] in DOCS
        if not (is_doc or rel.parts[0] == "uuvnet"):
            continue
        for m in FILE_PATH.finditer(text):
            why = path_problem(root, m.group(1), m.group(2))
            if why:
                line = text.count("\n", 0, m.start()) + 1
                out.append(f"{rel}:{line}: {m.group(0)}: {why}")
        if is_doc:
            for m in DOTTED.finditer(text):
                if m.group(1) in NOT_MODULES:
                    continue
                why = dotted_problem(root, m.group(1))
                if why:
                    line = text.count("\n", 0, m.start()) + 1
                    out.append(f"{rel}:{line}: {m.group(1)}: {why}")
    return out + layout_problems(root)


def test_model_has_the_ten_sections_in_order():
    assert list(model_sections(ROOT).items()) == list(SECTIONS.items())


def test_citation_parser_expands_ranges_and_lists():
    text = "a (model §2-3)\nb (model §1, 2, 4) and `docs/model.md` §9; docs/model.md §6–7"
    assert cited_sections(text) == [(1, 2), (1, 3), (2, 1), (2, 2), (2, 4), (2, 9), (2, 6), (2, 7)]


def test_every_citation_path_and_module_name_is_real():
    found = problems(ROOT)
    assert not found, "\n".join(found)


def test_docs_cite_the_model_at_all():
    """The scan is not vacuous: it sees the citations and paths that the docs hold."""
    cites = [n for f in files(ROOT, CITING) for _, n in cited_sections(f.read_text())]
    assert len(cites) > 50 and set(cites) == set(SECTIONS)
    paths = [m for f in files(ROOT, DOCS) for m in FILE_PATH.findall(f.read_text())]
    assert len(paths) > 20


@pytest.fixture
def tree_copy(tmp_path: Path) -> Path:
    """A copy of the scanned parts of the repository."""
    for place in CITING:
        src = ROOT / place
        if src.is_file():
            shutil.copy2(src, tmp_path / place)
        else:
            shutil.copytree(src, tmp_path / place, ignore=shutil.ignore_patterns("__pycache__"))
    return tmp_path


def test_negative_control_planted_faults_are_each_found(tree_copy: Path):
    assert problems(tree_copy) == []
    links = tree_copy / "uuvnet/physics/links.py"
    links.write_text(links.read_text() + "\n# the link rule again (model §3, 11)\n")
    doc = tree_copy / "docs/protocol.md"
    doc.write_text(
        doc.read_text()
        + "\nSee `uuvnet/robot/no_such_part.py`, `uuvnet.physics.signal.NoSuchModel`,\n"
        + "`uuvnet.sim.nowhere`, `tests/robot/test_agent.py::test_never_written`\n"
        + f"and the {FORBIDDEN} notes.\n"
    )
    found = problems(tree_copy)
    assert len(found) == 6, "\n".join(found)
    joined = "\n".join(found)
    assert "uuvnet/physics/links.py" in joined and "model §11" in joined
    for planted in ("uuvnet/robot/no_such_part.py", "NoSuchModel", "uuvnet.sim.nowhere",
                    "test_never_written", FORBIDDEN):  # fmt: skip
        assert planted in joined


def test_negative_control_a_missing_section_is_found(tree_copy: Path):
    model = tree_copy / "docs/model.md"
    model.write_text(model.read_text().replace("## §10 Per-run results", "## Results"))
    found = problems(tree_copy)
    assert found and all("model §10" in line for line in found)
    assert model_sections(tree_copy) != SECTIONS


def test_negative_control_a_module_missing_from_the_readme_layout_is_found(tree_copy: Path):
    readme = tree_copy / "README.md"
    readme.write_text(readme.read_text().replace("`links` (the true-link rule)", "more"))
    (tree_copy / "uuvnet/sim/extra.py").write_text('"""A module nobody listed."""\n')
    found = problems(tree_copy)
    assert len(found) == 2, found
    assert any("uuvnet.physics lists" in f and "'links'" in f for f in found), found
    assert any("uuvnet.sim lists" in f and "'extra'" in f for f in found), found
