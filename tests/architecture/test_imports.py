"""The dependency rule holds: import contracts, lazy imports with reasons, and no torch in the web process."""

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from architecture.local_imports import ROOT, local_imports

LINT_IMPORTS = Path(sys.executable).with_name("lint-imports")


def _lint_imports(cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [str(LINT_IMPORTS), "--no-cache"], cwd=cwd, env={"PYTHONPATH": str(cwd), "PATH": "/usr/bin:/bin"},
        capture_output=True, text=True, timeout=180,
    )  # fmt: skip


def test_the_import_contracts_hold():
    result = _lint_imports(ROOT)
    assert result.returncode == 0, result.stdout[-4000:]
    assert "BROKEN" not in result.stdout


@pytest.mark.slow
def test_a_pure_module_that_imports_django_breaks_a_contract(tmp_path):
    tree = tmp_path / "tree"
    shutil.copytree(ROOT, tree, ignore=shutil.ignore_patterns(".venv", ".git", "var", "node_modules", "__pycache__"))
    rules = tree / "annotation" / "labeling" / "rules.py"
    rules.write_text(rules.read_text() + "\nfrom django.db import models  # noqa\n")
    result = _lint_imports(tree)
    assert result.returncode != 0
    assert "Pure packages import no Django, DRF or Celery BROKEN" in " ".join(result.stdout.split())
    assert "annotation.labeling.rules is not allowed to import django" in result.stdout


def test_every_function_local_import_of_a_project_module_says_why():
    missing = [f"{imp.path}:{imp.line} {imp.module}" for imp in local_imports() if not imp.reason]
    assert not missing, "local imports without a comment saying why:\n" + "\n".join(missing)
