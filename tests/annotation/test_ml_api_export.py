"""Dataset exports: filters whose counts match the database, both formats, idempotent builds, flat memory."""

import io
import json
import tracemalloc
import zipfile
from collections import Counter
from datetime import timedelta

import numpy as np
import pytest
from django.test import Client
from django.utils import timezone

from annotation.access.roles import ANNOTATOR, ML_ENGINEER
from annotation.access.tokens import token_create
from annotation.datasets.exports import export_build, export_create, write_dataset
from annotation.datasets.filters import DatasetFilters, dataset_filters_parse
from annotation.models import Choice, DatasetExport, Preference
from annotation.sim.rollout import from_npz
from reward_models.models import SyntheticAnnotator

from factories import make_judged_pairs, make_project, make_ready_segments, make_user, wait_until

CHOICES = [Choice.A, Choice.B, Choice.EQUAL, Choice.CANT_TELL]


def _votes_plan(annotators, n_pairs: int, rng: np.random.Generator) -> list[list[tuple]]:
    """Random votes: three voters a pair (five for every 7th), each annotator with its own habits."""
    habits = [
        [0.7, 0.2, 0.05, 0.05],
        [0.45, 0.45, 0.05, 0.05],
        [0.3, 0.3, 0.2, 0.2],
        [0.1, 0.1, 0.1, 0.7],
        [0.5, 0.4, 0.1, 0.0],
    ]
    plan = []
    for i in range(n_pairs):
        k = 5 if i % 7 == 0 else 3
        voters = rng.choice(len(annotators), size=k, replace=False)
        plan.append([(annotators[v], CHOICES[rng.choice(4, p=habits[v % len(habits)])]) for v in voters])
    return plan


def _expected_outcome(choices: list[str]) -> tuple[str, float]:
    """Majority vote, written here again on purpose: the test does not trust the code under test."""
    counts = Counter(choices).most_common()
    if len(counts) > 1 and counts[0][1] == counts[1][1]:
        return "split", counts[0][1] / len(choices)
    winner = counts[0][0]
    return ("incomparable" if winner == "cant_tell" else str(winner)), counts[0][1] / len(choices)


def _quality_by_outcome(pairs, plan, outcomes) -> dict[int, float]:
    agree, total = Counter(), Counter()
    for pair, votes in zip(pairs, plan, strict=True):
        outcome = outcomes[pair.pk][0]
        if outcome == "split":
            continue
        for annotator, choice in votes:
            total[annotator.pk] += 1
            agree[annotator.pk] += choice == outcome or (choice == "cant_tell" and outcome == "incomparable")
    return {uid: agree[uid] / total[uid] for uid in total}


def _quality_by_others(pairs, plan) -> dict[int, float]:
    """Agreement with the strict majority of the other voters' a/b/equal answers (the dashboard's figure)."""
    agree, total = Counter(), Counter()
    for votes in plan:
        for i, (annotator, choice) in enumerate(votes):
            if choice == "cant_tell":
                continue
            others = Counter(c for j, (_, c) in enumerate(votes) if j != i and c != "cant_tell").most_common()
            if not others or (len(others) > 1 and others[0][1] == others[1][1]):
                continue
            total[annotator.pk] += 1
            agree[annotator.pk] += choice == others[0][0]
    return {uid: agree[uid] / total[uid] for uid in total}


def _expected_pairs(
    pairs,
    plan,
    *,
    unanimous=False,
    include_equal=True,
    include_incomparable=False,
    min_quality=None,
    metric="agreement",
    keep=None,
    voters="all",
    synthetic=frozenset(),
):
    """Pair ids a filter must keep, computed in plain Python from the votes that were cast."""
    outcomes = {p.pk: _expected_outcome([c for _, c in votes]) for p, votes in zip(pairs, plan, strict=True)}
    quality = _quality_by_outcome(pairs, plan, outcomes) if metric == "agreement" else _quality_by_others(pairs, plan)
    kept = set()
    for pair, votes in zip(pairs, plan, strict=True):
        outcome, agreement = outcomes[pair.pk]
        if outcome in ("incomparable", "split") and not include_incomparable:
            continue
        if outcome == "equal" and not include_equal:
            continue
        if unanimous and agreement < 1.0:
            continue
        if min_quality is not None and any(quality.get(a.pk, -1) < min_quality for a, _ in votes):
            continue
        if keep is not None and pair.pk not in keep:
            continue
        is_synthetic = {a.pk in synthetic for a, _ in votes}
        if (voters == "human" and True in is_synthetic) or (voters == "synthetic" and False in is_synthetic):
            continue
        kept.add(pair.pk)
    return kept


@pytest.fixture
def dataset(db):
    project = make_project()
    segments = make_ready_segments(project, 16, seed=3)
    annotators = [make_user(f"a{i}", role=ANNOTATOR) for i in range(6)]
    for annotator in annotators[3:]:  # half of them are scripted teachers
        SyntheticAnnotator.objects.create(user=annotator, teacher=SyntheticAnnotator.Teacher.ORACLE)
    plan = _votes_plan(annotators, 90, np.random.default_rng(7))
    pairs = make_judged_pairs(project, segments, plan)
    old = [p.pk for p in pairs[:30]]
    Preference.objects.filter(pair_id__in=old).update(created_at=timezone.now() - timedelta(days=3))
    synthetic = {a.pk for a in annotators[3:]}
    return {
        "project": project,
        "pairs": pairs,
        "plan": plan,
        "old": set(old),
        "segments": segments,
        "synthetic": synthetic,
    }


def _build(project, filters: dict, fmt="jsonl") -> tuple[DatasetExport, zipfile.ZipFile]:
    export = export_create(project=project, user=None, filters=dataset_filters_parse(data=filters), fmt=fmt)
    assert export_build(export_id=export.pk, chunk_size=7) == "built"
    export.refresh_from_db()
    with open(export.file.path, "rb") as fh:
        return export, zipfile.ZipFile(io.BytesIO(fh.read()))


def _jsonl(zf, name):
    return [json.loads(line) for line in zf.read(name).splitlines()]


FILTER_CASES = [
    ("default", {}, {}),
    ("unanimous", {"agreement": "unanimous"}, {"unanimous": True}),
    ("no equal", {"include_equal": False}, {"include_equal": False}),
    ("with incomparable", {"include_incomparable": True}, {"include_incomparable": True}),
    ("quality 0.6", {"min_annotator_quality": 0.6}, {"min_quality": 0.6}),
    ("dashboard agreement 0.3", {"min_annotator_quality": 0.3, "quality_metric": "loo_agreement"},
     {"min_quality": 0.3, "metric": "loo_agreement"}),
    ("unanimous, no equal, quality 0.5", {"agreement": "unanimous", "include_equal": False, "min_annotator_quality": 0.5},
     {"unanimous": True, "include_equal": False, "min_quality": 0.5}),
    ("people's votes only", {"voters": "human"}, {"voters": "human"}),
    ("synthetic votes only", {"voters": "synthetic"}, {"voters": "synthetic"}),
    ("people only, unanimous", {"voters": "human", "agreement": "unanimous"}, {"voters": "human", "unanimous": True}),
]  # fmt: skip


@pytest.mark.parametrize(("label", "filters", "expect"), FILTER_CASES, ids=[c[0] for c in FILTER_CASES])
def test_filters_keep_exactly_the_pairs_the_votes_call_for(dataset, label, filters, expect):
    expected = _expected_pairs(dataset["pairs"], dataset["plan"], synthetic=dataset["synthetic"], **expect)
    assert 0 < len(expected) < len(dataset["pairs"]) or label == "with incomparable"
    export, zf = _build(dataset["project"], filters)
    rows = _jsonl(zf, "preferences.jsonl")
    assert {r["pair_id"] for r in rows} == expected
    manifest = json.loads(zf.read("manifest.json"))
    assert manifest["counts"]["preferences"] == len(expected) == export.counts["preferences"]
    assert manifest["format_version"] == 1 and manifest["filters"]["agreement"] == filters.get("agreement", "majority")
    by_outcome = Counter(
        _expected_outcome([c for _, c in v])[0]
        for p, v in zip(dataset["pairs"], dataset["plan"], strict=True)
        if p.pk in expected
    )
    assert {k: v for k, v in manifest["counts"]["by_outcome"].items() if v} == dict(by_outcome)
    assert manifest["counts"]["judgements"] == sum(
        len(v) for p, v in zip(dataset["pairs"], dataset["plan"], strict=True) if p.pk in expected
    )
    # The same filters on the list endpoint give the same pairs.
    ml = make_user("mle", role=ML_ENGINEER)
    _, secret = token_create(user=ml, name="t")
    client = Client(headers={"Authorization": f"Token {secret}"})
    query = "&".join(f"{k}={str(v).lower() if isinstance(v, bool) else v}" for k, v in filters.items())
    listed, url = [], f"/api/v1/projects/{dataset['project'].pk}/preferences?limit=25&{query}"
    while url:
        page = client.get(url).json()
        listed += page["results"]
        url = page["next"]
    assert {r["pair_id"] for r in listed} == expected
    assert [(r["pair_id"], r["mu"], r["annotators"]) for r in listed] == [
        (r["pair_id"], r["mu"], r["annotators"]) for r in rows
    ]


def test_honeypot_quality_without_honeypots_keeps_nobody(dataset):
    from annotation.datasets.filters import quality_metrics

    assert {"agreement", "loo_agreement", "honeypot"} <= set(quality_metrics())
    export, zf = _build(dataset["project"], {"min_annotator_quality": 0.5, "quality_metric": "honeypot"})
    manifest = json.loads(zf.read("manifest.json"))
    assert export.counts["preferences"] == 0 and manifest["annotator_quality"] == {}


def test_manifest_records_the_quality_it_filtered_with(dataset):
    _, zf = _build(dataset["project"], {"min_annotator_quality": 0.6})
    manifest = json.loads(zf.read("manifest.json"))
    outcomes = {
        p.pk: _expected_outcome([c for _, c in v]) for p, v in zip(dataset["pairs"], dataset["plan"], strict=True)
    }
    expected = _quality_by_outcome(dataset["pairs"], dataset["plan"], outcomes)
    from annotation.datasets.selectors import annotator_anon_id

    project_id = dataset["project"].pk
    assert manifest["annotator_quality"] == {
        annotator_anon_id(project_id=project_id, user_id=u): pytest.approx(q, abs=1e-6) for u, q in expected.items()
    }


def test_time_range_filter(dataset):
    cut = (timezone.now() - timedelta(days=1)).isoformat()
    everything = _expected_pairs(dataset["pairs"], dataset["plan"])
    _, zf = _build(dataset["project"], {"created_after": cut})
    assert {r["pair_id"] for r in _jsonl(zf, "preferences.jsonl")} == everything - dataset["old"]
    _, zf = _build(dataset["project"], {"created_before": cut})
    assert {r["pair_id"] for r in _jsonl(zf, "preferences.jsonl")} == everything & dataset["old"]


def test_rows_segments_and_checksums(dataset):
    export, zf = _build(dataset["project"], {})
    rows = _jsonl(zf, "preferences.jsonl")
    row = rows[0]
    assert set(row) == {
        "pair_id",
        "kind",
        "segment_a",
        "segment_b",
        "outcome",
        "mu",
        "votes",
        "agreement",
        "annotators",
        "method",
        "created_at",
    }
    assert all(a.startswith("ann_") for r in rows for a in r["annotators"])
    assert all(len(r["annotators"]) == sum(r["votes"].values()) for r in rows)
    assert {tuple(r["mu"]) for r in rows} <= {(1.0, 0.0), (0.0, 1.0), (0.5, 0.5)}
    index = {s["segment_id"]: s for s in _jsonl(zf, "segments.jsonl")}
    assert set(index) == {r["segment_a"] for r in rows} | {r["segment_b"] for r in rows}
    manifest = json.loads(zf.read("manifest.json"))
    assert manifest["counts"]["segments"] == len(index)
    import hashlib

    assert manifest["sha256"]["preferences.jsonl"] == hashlib.sha256(zf.read("preferences.jsonl")).hexdigest()
    segment = dataset["segments"][0]
    if segment.pk in index:
        with np.load(io.BytesIO(zf.read(index[segment.pk]["file"]))) as npz:
            stored = from_npz(segment.trajectory.data.path)
            window = slice(segment.start, segment.start + segment.length)
            np.testing.assert_array_equal(npz["observations"], stored.observations[window])
            np.testing.assert_array_equal(npz["qpos"], stored.qpos[window])
            assert npz["actions"].shape == (segment.length, stored.actions.shape[1])
    with open(export.file.path, "rb") as fh:
        assert hashlib.sha256(fh.read()).hexdigest() == export.sha256


def test_parquet_holds_the_same_dataset(dataset):
    pq = pytest.importorskip("pyarrow.parquet")
    _, zf_json = _build(dataset["project"], {"include_incomparable": True})
    export, zf = _build(dataset["project"], {"include_incomparable": True}, fmt="parquet")
    prefs = pq.read_table(io.BytesIO(zf.read("preferences.parquet"))).to_pylist()
    rows = _jsonl(zf_json, "preferences.jsonl")
    assert [p["pair_id"] for p in prefs] == [r["pair_id"] for r in rows]
    assert [p["mu_a"] for p in prefs] == [None if r["mu"] is None else r["mu"][0] for r in rows]
    assert [p["annotators"] for p in prefs] == [r["annotators"] for r in rows]
    segs = pq.read_table(io.BytesIO(zf.read("segments.parquet")))
    assert segs.num_rows == export.counts["segments"]
    first = segs.slice(0, 1).to_pylist()[0]
    obs = np.asarray(first["observations"], dtype=np.float32).reshape(first["length"], first["obs_dim"])
    segment = next(s for s in dataset["segments"] if s.pk == first["segment_id"])
    stored = from_npz(segment.trajectory.data.path)
    np.testing.assert_array_equal(obs, stored.observations[segment.start : segment.start + segment.length])
    assert len(first["rewards"]) == first["length"]


def test_build_is_idempotent_and_versions_are_immutable(dataset):
    export, _ = _build(dataset["project"], {})
    name, digest = export.file.name, export.sha256
    assert export_build(export_id=export.pk) == "already_ready"
    export.refresh_from_db()
    assert (export.file.name, export.sha256) == (name, digest)
    make_judged_pairs(dataset["project"], dataset["segments"][::-1], [[(make_user("late", role=ANNOTATOR), Choice.A)]])
    later = export_create(project=dataset["project"], user=None, filters=DatasetFilters())
    assert later.version == export.version + 1


def test_a_claimed_build_is_not_run_twice(dataset):
    export = export_create(project=dataset["project"], user=None, filters=DatasetFilters())
    DatasetExport.objects.filter(pk=export.pk).update(status="running", started_at=timezone.now())
    assert export_build(export_id=export.pk) == "in_progress"
    DatasetExport.objects.filter(pk=export.pk).update(started_at=timezone.now() - timedelta(hours=2))
    assert export_build(export_id=export.pk) == "built"  # a worker that died long ago is taken over


class _Sink:
    """An unseekable output that keeps nothing: what a streamed response body would be."""

    def __init__(self) -> None:
        self.size = 0

    def write(self, data) -> int:
        self.size += len(data)
        return len(data)

    def flush(self) -> None:
        pass


def _peak_bytes(project, fmt: str) -> int:
    sink = _Sink()
    tracemalloc.start()
    try:
        write_dataset(
            project=project, filters=DatasetFilters(), snapshot_at=timezone.now(), fmt=fmt, out=sink, chunk_size=200
        )
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


@pytest.mark.slow
@pytest.mark.parametrize("fmt", ["jsonl", "parquet"])
def test_memory_stays_flat_from_n_to_4n_preferences(db, fmt):
    annotators = [make_user(f"m{i}", role=ANNOTATOR) for i in range(5)]
    rng = np.random.default_rng(1)
    projects = {}
    for n in (600, 2400):
        projects[n] = make_project()
        segments = make_ready_segments(projects[n], 72, seed=n)
        make_judged_pairs(
            projects[n],
            segments,
            [[(annotators[i], Choice.A) for i in rng.choice(5, 3, replace=False)] for _ in range(n)],
        )
    _peak_bytes(projects[600], fmt)  # first use: imports, compiled queries, pyarrow's pools
    peaks = {n: _peak_bytes(project, fmt) for n, project in projects.items()}
    # Four times the preferences (and twice the segments): the peak may not grow by more than a small margin.
    print(fmt, peaks)
    assert peaks[2400] < peaks[600] * 1.10 + 256 * 1024, peaks


@pytest.mark.worker
@pytest.mark.slow
@pytest.mark.django_db(transaction=True)
def test_the_worker_builds_an_export_started_over_http(celery_worker):
    project = make_project()
    segments = make_ready_segments(project, 6)
    annotators = [make_user(f"w{i}", role=ANNOTATOR) for i in range(3)]
    make_judged_pairs(project, segments, [[(a, Choice.B) for a in annotators]] * 4)
    ml = make_user("mle", role=ML_ENGINEER)
    _, secret = token_create(user=ml, name="t")
    client = Client(headers={"Authorization": f"Token {secret}"})
    started = client.post(
        f"/api/v1/projects/{project.pk}/exports/start", {"format": "parquet"}, content_type="application/json"
    )
    assert started.status_code == 202 and started.json()["status"] == "pending"
    done = wait_until(
        lambda: (
            (r := client.get(f"/api/v1/exports/{started.json()['id']}").json())["status"] in ("ready", "failed") and r
        ),
        timeout=90,
        what="the export to be built by the worker",
    )
    assert done["status"] == "ready", done["error"]
    assert done["counts"]["preferences"] == 4 and done["progress"] == 1.0 and len(done["sha256"]) == 64
