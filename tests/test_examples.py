"""Every script in examples/ runs as written and asserts what it prints.

Each example checks its own claims with ``assert``; this test runs it in-process (``runpy``, as
``__main__``, so under the suite's strict JAX settings) with the arguments below, which only move
its output files into the test's directory and skip a picture.
"""

import runpy
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"

# Command-line arguments per example; "{tmp}" is the test's own directory.
ARGS = {
    "paper_monitor.py": [],
    # --no-plot: the picture's exact clearance samples compile a program of their own;
    # tests/test_planners_robot.py draws it through `jaxcollide plan --plot`.
    "plan_paper.py": ["--out", "{tmp}", "--no-plot"],
}
# Files an example promises to write into "{tmp}".
WRITES = {"plan_paper.py": ["traj.npz"]}


def test_every_example_is_run():
    assert sorted(p.name for p in EXAMPLES.glob("*.py")) == sorted(ARGS)


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(ARGS))
def test_example_runs_and_checks_itself(name, tmp_path, monkeypatch, capsys):
    path = EXAMPLES / name
    argv = [a.replace("{tmp}", str(tmp_path)) for a in ARGS[name]]
    monkeypatch.setattr(sys, "argv", [str(path), *argv])
    try:
        runpy.run_path(str(path), run_name="__main__")
    except SystemExit as exit:
        assert exit.code in (0, None), f"{name} exited with {exit.code}"
    assert capsys.readouterr().out.strip(), f"{name} printed nothing"
    for f in WRITES.get(name, []):
        assert (tmp_path / f).is_file(), f"{name} did not write {f}"
