"""The README's Python snippets run as written (each in a fresh namespace, in the repo root)."""

import os
import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"
SNIPPETS = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)


def test_readme_has_snippets():
    assert len(SNIPPETS) >= 5


@pytest.mark.parametrize("index", range(len(SNIPPETS)))
def test_readme_snippet_runs(index, tmp_path, monkeypatch):
    monkeypatch.chdir(README.parent)
    code = SNIPPETS[index].replace("/tmp/", f"{tmp_path}{os.sep}")
    exec(compile(code, f"README.md snippet {index}", "exec"), {"__name__": "__readme__"})
