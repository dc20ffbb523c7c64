"""The dataset-loading snippets of docs/API.md run, with the client's own dependencies, on real exports."""

from __future__ import annotations

import ast
import re
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

from annotation.access.roles import ANNOTATOR
from annotation.datasets.exports import export_build, export_create
from annotation.datasets.filters import dataset_filters_parse
from annotation.models import Choice

from factories import make_judged_pairs, make_project, make_ready_segments, make_user

ROOT = Path(__file__).resolve().parents[2]
#: What the client's `datasets` extra installs (clipwise_client/pyproject.toml), by import name.
DATASETS_EXTRA = {"numpy", "pyarrow"}


def _loading_snippets() -> list[str]:
    text = (ROOT / "docs" / "API.md").read_text()
    section = text.split("### Loading a dataset for training", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"```python\n(.*?)```", section, flags=re.S)


def _imports(code: str) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(code)):
        if isinstance(node, ast.Import):
            names |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module.split(".")[0])
    return names


def _export(project, fmt: str) -> Path:
    export = export_create(project=project, user=None, filters=dataset_filters_parse(data={}), fmt=fmt)
    assert export_build(export_id=export.pk) == "built"
    export.refresh_from_db()
    return Path(export.file.path)


@pytest.mark.django_db
def test_the_dataset_loading_snippets_run_on_real_exports(tmp_path, monkeypatch):
    snippets = _loading_snippets()
    assert len(snippets) == 2 and "pyarrow" in snippets[1]
    for code in snippets:  # nothing beyond the standard library and the `datasets` extra
        assert _imports(code) - set(sys.stdlib_module_names) <= DATASETS_EXTRA, _imports(code)

    project = make_project()
    segments = make_ready_segments(project, 6)
    annotators = [make_user(f"snip{i}", role=ANNOTATOR) for i in range(3)]
    make_judged_pairs(
        project, segments, [[(a, Choice.A) for a in annotators]] * 3 + [[(a, Choice.B) for a in annotators]] * 2
    )
    monkeypatch.chdir(tmp_path)

    shutil.copy(_export(project, "jsonl"), tmp_path / "dataset.zip")
    jsonl: dict = {}
    exec(snippets[0], jsonl)  # noqa: S102 (the documentation's own code)
    n = len(jsonl["prefs"])
    assert n == 5 and jsonl["obs_a"].shape[0] == n and jsonl["obs_a"].shape[2] == 17
    assert jsonl["act_b"].shape[:2] == jsonl["obs_b"].shape[:2] and jsonl["act_b"].shape[2] == 6
    assert sorted(jsonl["mu_a"].tolist()) == [0.0, 0.0, 1.0, 1.0, 1.0]

    shutil.copy(_export(project, "parquet"), tmp_path / "dataset.zip")
    parquet: dict = {}
    exec(snippets[1], parquet)  # noqa: S102
    by_pair = {p["pair_id"]: i for i, p in enumerate(jsonl["prefs"])}
    for i, p in enumerate(parquet["prefs"]):  # the same data in both layouts
        np.testing.assert_array_equal(parquet["obs_a"][i], jsonl["obs_a"][by_pair[p["pair_id"]]])
        assert parquet["mu_a"][i] == jsonl["mu_a"][by_pair[p["pair_id"]]]
