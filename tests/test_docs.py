"""The documentation: the README is a front door, the site builds with `mkdocs build --strict`,
and every table in the docs is the one its results file makes (scripts/docs_tables.py)."""

import importlib.util
import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _tables_module():
    spec = importlib.util.spec_from_file_location("docs_tables", ROOT / "scripts" / "docs_tables.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_every_committed_table_matches_its_results_file():
    res = subprocess.run([sys.executable, str(ROOT / "scripts" / "docs_tables.py"), "--check"],
                         capture_output=True, text=True)
    assert res.returncode == 0, res.stderr


def test_the_check_fails_when_a_results_file_changes(tmp_path, monkeypatch):
    tables = _tables_module()
    bench = tmp_path / "bench"
    shutil.copytree(ROOT / "docs" / "bench", bench)
    data = json.loads((bench / "kinematics.json").read_text())
    data["ik"][0]["success_rate"] = 0.5
    (bench / "kinematics.json").write_text(json.dumps(data))
    page = (ROOT / "docs" / "benchmarks.md").read_text()
    assert tables.render_page(page, "benchmarks.md") == page  # the committed page is what the JSON makes
    monkeypatch.setattr(tables, "BENCH", bench)
    changed = tables.render_page(page, "benchmarks.md")
    assert changed != page and "| 50.00 % |" in changed


def test_every_page_names_only_known_tables():
    tables = _tables_module()
    for page in tables.PAGES:
        for name in re.findall(r"<!-- table: ([\w-]+) -->", page.read_text()):
            assert name in tables.TABLES, f"{page.name}: {name}"


def test_readme_is_a_front_door():
    text = (ROOT / "README.md").read_text()
    assert len(text.splitlines()) <= 250
    first = re.search(r"```sh\n(.*?)```", text, re.S).group(1).splitlines()
    assert first[0].startswith("pip install -e . && pcckit ik ") and first[1] == "bash scripts/test"
    for link in re.findall(r"\]\(((?:docs|runtime)/[^)#]+)", text):
        assert (ROOT / link).exists(), link
    assert (ROOT / "docs" / "view.png").exists()


@pytest.mark.skipif(importlib.util.find_spec("mkdocs") is None, reason="mkdocs not installed (test extra)")
def test_the_site_builds_strictly(tmp_path):
    res = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(tmp_path / "site")],
                         capture_output=True, text=True, cwd=ROOT, env={"NO_MKDOCS_2_WARNING": "1", "PATH": "/usr/bin:/bin",
                                                                         "HOME": str(tmp_path)})
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    api = (tmp_path / "site" / "python-api" / "index.html").read_text()
    assert "solve_ik_batch" in api and "IKSettings" in api  # made from the docstrings
