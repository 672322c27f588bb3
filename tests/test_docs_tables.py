"""docs/benchmarks.md's and docs/real_cell.md's generated tables are what benchmarks/docs_tables.py renders
from docs/results/."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

import pytest

from conftest import REPO

# The judge's table is rendered with grasp_daemon.sim.benchmark, which needs the simulator.
pytestmark = pytest.mark.sim

SCRIPT = REPO / "benchmarks" / "docs_tables.py"
DOCS = REPO / "docs" / "benchmarks.md"
CELL_DOCS = REPO / "docs" / "real_cell.md"


def check(docs):
    files = [docs, docs.parent / CELL_DOCS.name]
    return subprocess.run([sys.executable, str(SCRIPT), "--check", *(f"--docs={path}" for path in files)],
                          capture_output=True, text=True, timeout=30)


def copy_of_the_docs(tmp_path):
    shutil.copy(DOCS, tmp_path / "benchmarks.md")
    shutil.copy(CELL_DOCS, tmp_path / CELL_DOCS.name)
    shutil.copytree(DOCS.parent / "results", tmp_path / "results")
    return tmp_path / "benchmarks.md"


def test_the_committed_tables_match_their_json_and_the_docs_stay_short():
    run = check(DOCS)
    assert run.returncode == 0, run.stderr
    assert len(DOCS.read_text().splitlines()) <= 500
    assert len(CELL_DOCS.read_text().splitlines()) <= 300


def test_a_figure_changed_in_its_json_fails_the_check_naming_the_table(tmp_path):
    docs = copy_of_the_docs(tmp_path)
    measured = tmp_path / "results" / "gate-fuzz.seed0.json"
    written = json.loads(measured.read_text())
    written["figures"]["unsafe"] += 1
    measured.write_text(json.dumps(written))
    run = check(docs)
    assert run.returncode == 1
    assert "gate-fuzz" in run.stderr and "soak" not in run.stderr


def test_a_missing_json_is_an_error_naming_the_file(tmp_path):
    docs = copy_of_the_docs(tmp_path)
    (tmp_path / "results" / "soak.faults.json").unlink()
    run = check(docs)
    assert run.returncode == 1
    assert "soak.faults.json is missing" in run.stderr
