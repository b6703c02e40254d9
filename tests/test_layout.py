"""The layout is the architecture: rules about how the modules depend on each other, checked on the
sources (nothing is imported or run).

* the command line is a leaf: no library module imports ``jaxcollide.cli``, and the core never
  names ``planners`` (whose subcommand arrives through an entry point);
* no import cycles;
* no module imports another module's private names (what is shared has a public name in the module
  that owns it), and none reaches into another object's private attributes through a module;
* the text users read (README, docs, docstrings and comments of the library, planners and
  examples) speaks of the library as it is: no development sessions, dates or machine names.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _imports(path: Path) -> set[str]:
    """Every module a file imports, at any depth (function-level imports included)."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.add(node.module)
            out |= {f"{node.module}.{a.name}" for a in node.names}
    return out


def _modules() -> dict[str, Path]:
    mods = {}
    for pkg in ("jaxcollide", "planners"):
        for f in (ROOT / pkg).rglob("*.py"):
            parts = list(f.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            mods[".".join(parts)] = f
    return mods


def test_no_library_module_imports_the_cli():
    cli_dir = ROOT / "jaxcollide" / "cli"
    offenders = []
    for name, f in _modules().items():
        if cli_dir in f.parents or name == "planners.cli":
            continue
        bad = {m for m in _imports(f) if m == "jaxcollide.cli" or m.startswith("jaxcollide.cli.")}
        if bad:
            offenders.append((name, sorted(bad)))
    assert offenders == []
    # The core does not name the planners anywhere (plan arrives through its entry point).
    core = [n for n, f in _modules().items() if n.startswith("jaxcollide")]
    assert [n for n in core if any(m.startswith("planners") for m in _imports(_modules()[n]))] == []


def test_no_import_cycles():
    """The import graph of jaxcollide and planners (function-level imports included, a package's
    own parents excluded: importing a.b always imports a first) has no cycle."""
    mods = _modules()
    graph = {}
    for name, f in mods.items():
        parents = {name.rsplit(".", k)[0] for k in range(1, name.count(".") + 1)}
        graph[name] = {m for m in _imports(f) if m in mods and m != name and m not in parents}
    state: dict[str, int] = {}

    def visit(n, stack):
        state[n] = 1
        for m in sorted(graph[n]):
            if state.get(m) == 1:
                raise AssertionError("import cycle: " + " -> ".join([*stack, m]))
            if m not in state:
                visit(m, [*stack, m])
        state[n] = 2

    for n in sorted(graph):
        if n not in state:
            visit(n, [n])


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def _private_uses(path: Path, own: str) -> list[str]:
    """Private names ``path`` takes from other modules of the project: ``from m import _x``,
    ``import m._x``, and ``alias._x`` where ``alias`` names a project module (or an attribute
    chain through one)."""
    tree = ast.parse(path.read_text())
    found = []
    aliases = {}  # local name -> module it binds
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            if not node.module.startswith(("jaxcollide", "planners")):
                continue
            if any(_private(p) for p in node.module.split(".")):
                found.append(f"from {node.module} import ...")
            for a in node.names:
                if _private(a.name):
                    found.append(f"from {node.module} import {a.name}")
                aliases[a.asname or a.name] = f"{node.module}.{a.name}"
        elif isinstance(node, ast.Import):
            for a in node.names:
                if not a.name.startswith(("jaxcollide", "planners")):
                    continue
                if any(_private(p) for p in a.name.split(".")):
                    found.append(f"import {a.name}")
                aliases[(a.asname or a.name).split(".")[0]] = (a.asname and a.name) or a.name
    mods = set(_modules())
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and _private(node.attr):
            base = node.value
            while isinstance(base, ast.Attribute):
                base = base.value
            if isinstance(base, ast.Name) and aliases.get(base.id) in mods:
                if aliases[base.id] != own:
                    found.append(f"{ast.unparse(node)}")
    return found


def test_no_module_uses_another_modules_private_names():
    offenders = {}
    for name, f in _modules().items():
        bad = _private_uses(f, name)
        if bad:
            offenders[name] = bad
    assert offenders == {}


# Patterns of development history in text users read (dates, numbered sessions, machine names,
# before/after figures).
_HISTORY = re.compile(
    r"session[s]? ?[0-9]+|session (?:rows?|table)|20[0-9]{2}-[01][0-9]-[0-3][0-9]"
    r"|\bxeon\b|\bepyc\b|avx-?512",
    re.IGNORECASE,
)


def test_user_facing_text_has_no_development_history():
    files = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
    for pkg in ("jaxcollide", "planners", "examples"):
        files += sorted((ROOT / pkg).rglob("*.py"))
    hits = []
    for f in files:
        for k, line in enumerate(f.read_text().splitlines(), 1):
            if _HISTORY.search(line):
                hits.append(f"{f.relative_to(ROOT)}:{k}: {line.strip()}")
    assert hits == []
