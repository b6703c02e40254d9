"""The README's Python snippets run as written and check themselves; its layout names real paths.

Each snippet runs in a fresh namespace, in the repository root, with ``/tmp/`` replaced by the
test's own directory. A snippet states what it promises with ``assert`` (the value its comment
gives), so running it checks the README.
"""

import os
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
TEXT = README.read_text()
SNIPPETS = re.findall(r"```python\n(.*?)```", TEXT, flags=re.S)


def test_readme_has_a_snippet_per_use():
    # shapes, robots, monitor, URDF, collision matrix and maps, planning and avoidance
    assert len(SNIPPETS) >= 6


@pytest.mark.parametrize("index", range(len(SNIPPETS)))
def test_readme_snippet_checks_itself(index):
    assert re.search(r"^assert ", SNIPPETS[index], flags=re.M), (
        f"README snippet {index} asserts nothing: state its promised values with assert"
    )


@pytest.mark.parametrize("index", range(len(SNIPPETS)))
def test_readme_snippet_runs(index, tmp_path, monkeypatch):
    monkeypatch.chdir(ROOT)
    code = SNIPPETS[index].replace("/tmp/", f"{tmp_path}{os.sep}")
    exec(compile(code, f"README.md snippet {index}", "exec"), {"__name__": "__readme__"})


def _layout_paths() -> list[str]:
    block = re.search(r"## Layout\n+```\n(.*?)```", TEXT, flags=re.S)
    assert block, "README.md has no ## Layout block"
    # An entry starts at the line's first column; indented lines continue its description.
    return [line.split()[0] for line in block.group(1).splitlines() if line[:1].strip()]


def test_readme_layout_names_existing_paths():
    paths = _layout_paths()
    assert len(paths) >= 10
    missing = [p for p in paths if not (ROOT / p.rstrip("/")).exists()]
    assert not missing, f"README.md's layout names paths that do not exist: {missing}"


def test_readme_links_point_to_files():
    links = re.findall(r"\]\(([^)#:]+)\)", TEXT)
    missing = [p for p in links if not (ROOT / p).exists()]
    assert not missing, f"README.md links to missing files: {missing}"
