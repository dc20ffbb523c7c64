"""Factories and small helpers for tests: real rows made through the real services."""

import importlib.util
import io
import time
from datetime import datetime
from pathlib import Path

import numpy as np
import pytest
from django.contrib.auth import get_user_model
from django.contrib.auth.models import Group
from django.db.models import Q

from annotation.models import Membership, Project
from annotation.sim.envs import env_spec


#: The project role a PM-like or ML user gets from the tests' open tenancy (make_project, make_user).
def _staff_role(user) -> str | None:
    from annotation.access.roles import ML_ENGINEER, PROJECT_MANAGER

    if user.is_superuser:
        return None  # superusers see every project without a membership
    names = set(user.groups.values_list("name", flat=True))
    if user.is_staff or PROJECT_MANAGER in names:
        return Membership.Role.PM
    if ML_ENGINEER in names:
        return Membership.Role.ML_ENGINEER
    return None


def _staff_join(*, users, projects) -> None:
    for user in users:
        role = _staff_role(user)
        if role:
            for project in projects:
                Membership.objects.get_or_create(project=project, user=user, defaults={"role": role})


def make_project(*, open_tenancy: bool = True, **overrides) -> Project:
    """A HalfCheetah project with a unique name; any field can be overridden.

    Its annotators may answer at once: the watching rule and the speed check are off
    (require_watching=False, too_fast_window=0) unless a test asks for them, because most tests
    lease and answer in the same breath. Their own tests turn them on.

    Open tenancy (the default, what the data migration gives an old deployment): every PM, staff
    user and ML engineer that exists joins the project in their role, and make_user's PMs and ML
    engineers join every project that exists. Tenancy tests pass open_tenancy=False to both and
    grant memberships themselves.
    """
    make_project.counter += 1
    fields = {
        "name": f"Test project {make_project.counter}",
        "environment": "HalfCheetah-v5",
        "require_watching": False,
        "too_fast_window": 0,
    }
    fields.update(overrides)
    project = Project.objects.create(**fields)
    if open_tenancy:
        _staff_join(
            users=get_user_model().objects.filter(Q(is_staff=True) | Q(groups__isnull=False)).distinct(),
            projects=[project],
        )
    return project


make_project.counter = 0


def make_user(
    username: str, *, role: str | None = None, password: str = "test-pass-123", open_tenancy: bool = True, **fields
):
    """A user, optionally in one of the role groups; a PM or ML engineer joins every project (see make_project)."""
    user = get_user_model().objects.create_user(username=username, password=password, **fields)
    if role:
        group, _ = Group.objects.get_or_create(name=role)
        user.groups.add(group)
    if open_tenancy:
        _staff_join(users=[user], projects=Project.objects.all())
    return user


def trajectory_arrays(env_id: str = "HalfCheetah-v5", steps: int = 90, *, seed: int = 0) -> dict[str, np.ndarray]:
    """Valid trajectory arrays for env_id with random (but finite, well-shaped) content."""
    spec = env_spec(env_id)
    rng = np.random.default_rng(seed)
    return {
        "qpos": rng.normal(scale=0.1, size=(steps, spec.nq)),
        "qvel": rng.normal(scale=0.1, size=(steps, spec.nv)),
        "observations": rng.normal(size=(steps, spec.obs_dim)).astype(np.float32),
        "actions": rng.uniform(-1, 1, size=(steps, spec.act_dim)).astype(np.float32),
        "rewards": rng.normal(size=steps).astype(np.float32),
    }


def npz_bytes(**arrays) -> bytes:
    """Pack arrays into .npz bytes, as an ML engineer would with np.savez."""
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def wait_until(predicate, *, timeout: float = 60.0, interval: float = 0.2, what="condition"):
    """Poll predicate() until it returns a truthy value, or fail the test after timeout seconds.

    ``what`` says what was awaited: a string, or a callable called only on failure (so that
    workers' logs, for example, are read when the wait ends, not when it starts).
    """
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(interval)
    pytest.fail(f"timed out after {timeout:.0f} s waiting for {what() if callable(what) else what}")


def make_ready_segments(project, n: int, *, seed: int = 0):
    """n segments of a real uploaded trajectory whose clips are marked ready.

    The clips point at one small placeholder file instead of rendered media: tests of
    leasing and voting need ready clips, not pictures (rendering has its own tests).
    """
    from annotation.media.segments import segment_steps
    from annotation.media.trajectories import trajectory_create_from_upload

    steps = segment_steps(project) * n
    traj = trajectory_create_from_upload(
        project=project, fileobj=npz_bytes(**trajectory_arrays(project.environment, steps, seed=seed))
    )
    mark_clips_ready([traj])
    return list(traj.segments.order_by("start"))


def make_qualified(user, project):
    """Admit the user to the project as a qualified annotator."""
    from django.utils import timezone

    membership, _ = Membership.objects.update_or_create(
        project=project, user=user, defaults={"role": Membership.Role.ANNOTATOR, "qualified_at": timezone.now()}
    )
    return membership


def make_judged_pairs(project, segments, votes: list[list[tuple]], *, kind: str = "production"):
    """Complete pairs with the given votes, written in bulk (for datasets and exports, not for leasing).

    Args:
        segments: the segments to pair up; pair i compares the i-th distinct 2-combination.
        votes: per pair, a list of (annotator, choice in segment terms) — the pair's judgements.

    Returns:
        The pairs, in order. Each has its slots, submitted assignments, judgements and the
        majority-vote Preference that annotation.labeling.aggregation would have written.
    """
    import itertools
    import uuid as _uuid
    from collections import Counter

    from django.utils import timezone

    from annotation.labeling.rules import MU, majority
    from annotation.models import Assignment, Judgement, Pair, Preference, Slot

    combos = itertools.combinations(segments, 2)
    now = timezone.now()
    pairs = []
    for pair_votes in votes:
        a, b = next(combos)
        pairs.append(
            Pair(project=project, segment_a=a, segment_b=b, kind=kind, required_votes=len(pair_votes), votes=len(pair_votes),
                 state=Pair.State.COMPLETE, completed_at=now)
        )  # fmt: skip
    pairs = Pair.objects.bulk_create(pairs, batch_size=2000)
    slots, assignments = [], []
    for pair, pair_votes in zip(pairs, votes, strict=True):
        for n, (annotator, _choice) in enumerate(pair_votes):
            slots.append(Slot(pair=pair, number=n, filled=True))
            assignments.append(
                Assignment(
                    pair=pair,
                    annotator=annotator,
                    left_is_a=bool(n % 2),
                    state="submitted",
                    leased_at=now,
                    expires_at=now,
                )
            )
    slots = Slot.objects.bulk_create(slots, batch_size=5000)
    assignments = Assignment.objects.bulk_create(assignments, batch_size=5000)
    judgements, preferences = [], []
    k = 0
    for pair, pair_votes in zip(pairs, votes, strict=True):
        choices = []
        for annotator, choice in pair_votes:
            judgements.append(
                Judgement(pair=pair, slot=slots[k], annotator=annotator, assignment=assignments[k], choice=choice,
                          left_is_a=assignments[k].left_is_a, decision_ms=800, client_id=_uuid.uuid4())
            )  # fmt: skip
            choices.append(choice)
            k += 1
        winner, top = majority(choices)
        outcome = "split" if winner is None else ("incomparable" if winner == "cant_tell" else winner)
        counts = Counter(choices)
        preferences.append(
            Preference(pair=pair, outcome=outcome, mu_a=MU.get(outcome), votes_a=counts["a"], votes_b=counts["b"],
                       votes_equal=counts["equal"], votes_cant_tell=counts["cant_tell"], agreement=top / len(choices))
        )  # fmt: skip
    Judgement.objects.bulk_create(judgements, batch_size=5000)
    Preference.objects.bulk_create(preferences, batch_size=5000)
    return pairs


def judgements_backdate(times: dict[int, datetime]) -> None:
    """Test data only: set judgements' created_at (by id), which auto_now_add and the append-only rule forbid.

    The application never does this: judgements are append-only (docs/adr/0029). The fixture writes
    the times with plain SQL (past the ORM's guard) with this transaction's triggers off
    (session_replication_role, a superuser's setting, as the test database's user is), then on again.
    """
    from django.db import connection, transaction

    if not times:
        return
    with transaction.atomic(), connection.cursor() as cur:
        if connection.vendor == "postgresql":
            cur.execute("SET LOCAL session_replication_role = replica")
        cur.executemany(
            "UPDATE annotation_judgement SET created_at = %s WHERE id = %s", [(t, pk) for pk, t in times.items()]
        )
        if connection.vendor == "postgresql":
            cur.execute("SET LOCAL session_replication_role = origin")


def make_oracle_preferences(project, n: int, *, seed: int = 0, kind: str = "production"):
    """n complete pairs of the project's segments, each with the oracle's preference by true return.

    Test data for training: the judgement pipeline that normally produces these rows has
    its own tests.
    """
    import numpy as np

    from annotation.labeling.pairs import pair_create
    from annotation.models import Pair, Preference, Segment

    rng = np.random.default_rng(seed)
    segs = list(Segment.objects.filter(project=project).exclude(true_return=None))
    made = []
    while len(made) < n:
        a, b = rng.choice(len(segs), size=2, replace=False)
        sa, sb = segs[a], segs[b]
        if Pair.objects.filter(project=project, segment_a=sa, segment_b=sb).exists():
            continue
        pair = pair_create(project=project, segment_a=sa, segment_b=sb, kind=kind)
        outcome = "a" if sa.true_return > sb.true_return else "b"
        Preference.objects.create(pair=pair, outcome=outcome, mu_a=1.0 if outcome == "a" else 0.0,
                                  votes_a=3 * (outcome == "a"), votes_b=3 * (outcome == "b"), agreement=1.0)  # fmt: skip
        Pair.objects.filter(pk=pair.pk).update(state=Pair.State.COMPLETE)
        made.append(pair)
    return made


def mark_clips_ready(trajectories) -> None:
    """Mark the clips of these trajectories ready with one small placeholder file (make_ready_segments uses it).

    For rollouts, whose true rewards tests need, when the tests need ready clips but not pictures.
    """
    from django.core.files.base import ContentFile
    from django.core.files.storage import default_storage

    from annotation.models import Clip

    name = "test-placeholders/clip.bin"
    if not default_storage.exists(name):
        default_storage.save(name, ContentFile(b"placeholder"))
    Clip.objects.filter(segment__trajectory__in=list(trajectories)).update(
        status=Clip.Status.READY,
        video=name,
        poster=name,
        frames=name,
        fps=30,
        duration_s=1.5,
        n_frames=45,
        width=256,
        height=256,
    )


def quality_computed(project):
    """What the quality worker does after votes: compute and store the project's snapshot (pages only show it)."""
    from annotation.quality.snapshot import quality_snapshot_refresh

    return quality_snapshot_refresh(project=project)


def closed_loop_service():
    """examples/closed_loop.py's Service class (the example is a script, not a package)."""
    path = Path(__file__).resolve().parents[1] / "examples" / "closed_loop.py"
    spec = importlib.util.spec_from_file_location("closed_loop_example", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.Service
