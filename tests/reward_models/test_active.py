"""Active selection after a run: disagreement first, near-duplicates out, the random phase respected, retraining."""

import io
import secrets
import tempfile
from pathlib import Path

import numpy as np
import pytest
import torch
from django.utils import timezone

from annotation.labeling.leasing import pair_next_for
from annotation.labeling.pairs import pair_create
from annotation.media.segments import segment_steps
from annotation.media.trajectories import trajectory_create_from_upload
from annotation.models import Pair, Preference
from reward_models.ml.bundle import save_bundle
from reward_models.ml.models import Ensemble, MlpReward
from reward_models.ml.normalize import RewardNormalization
from reward_models.models import RewardModelRun
from reward_models.selectors import project_in_random_phase
from reward_models.services.active import project_rescore
from reward_models.services.bundles import bundle_store
from reward_models.services.retrain import projects_due_for_retraining, retrain_due_projects

from factories import make_oracle_preferences, make_project, make_qualified, make_user, mark_clips_ready, npz_bytes

pytestmark = pytest.mark.django_db

OBS, ACT = 17, 6  # HalfCheetah


def _segments(project, values: dict[str, tuple[float, ...]], *, training_step: int | None = None, seed: int = 0):
    """One uploaded trajectory whose i-th segment has constant observation dims 0..k set to values[name]."""
    length = segment_steps(project)
    n = len(values)
    obs = np.zeros((n * length, OBS), np.float32)
    for i, v in enumerate(values.values()):
        obs[i * length : (i + 1) * length, : len(v)] = v
    rng = np.random.default_rng(seed)
    arrays = {
        "qpos": rng.normal(scale=0.1, size=(n * length, 9)),
        "qvel": rng.normal(scale=0.1, size=(n * length, 9)),
        "observations": obs,
        "actions": np.zeros((n * length, ACT), np.float32),
        "rewards": obs[:, 1].copy(),  # true reward: dimension 1
    }
    traj = trajectory_create_from_upload(project=project, fileobj=npz_bytes(**arrays), training_step=training_step)
    mark_clips_ready([traj])
    segs = list(traj.segments.order_by("start"))
    return dict(zip(values, segs, strict=True))


def _disagreeing_run(project, *, ensemble_size: int = 2) -> RewardModelRun:
    """A finished run whose two members agree on observation dim 1 and disagree on dim 0.

    Member 1: r = 0.1 (x0 + x1); member 2: r = 0.1 (-x0 + x1) (one linear layer each, inputs unnormalized).
    """
    members = []
    for sign in (1.0, -1.0)[:ensemble_size]:
        m = MlpReward(OBS, ACT, hidden_sizes=())
        with torch.no_grad():
            m.head.weight.zero_()
            m.head.bias.zero_()
            m.head.weight[0, 0] = 0.1 * sign
            m.head.weight[0, 1] = 0.1
        members.append(m)
    run = RewardModelRun.objects.create(
        project=project, ensemble_size=ensemble_size, status=RewardModelRun.Status.SUCCEEDED,
        finished_at=timezone.now(), usable=True,
    )  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:
        directory = save_bundle(Path(tmp), model=Ensemble(members), normalization=RewardNormalization(0.0, 1.0, 1))
        RewardModelRun.objects.filter(pk=run.pk).update(**bundle_store(run=run, directory=directory))
    run.refresh_from_db()
    return run


def _prefer(project, a, b):
    pair = pair_create(project=project, segment_a=a, segment_b=b)
    Pair.objects.filter(pk=pair.pk).update(state=Pair.State.COMPLETE, votes=pair.required_votes)
    return Preference.objects.create(pair=pair, outcome="a", mu_a=1.0, votes_a=3, agreement=1.0)


@pytest.fixture
def active_project():
    project = make_project(
        name="Active", selection_strategy="active", random_phase_pairs=3, overlap_fraction=0.0, honeypot_rate=0.0
    )
    segs = _segments(
        project,
        {
            "zero": (0.0, 0.0),
            "left": (1.0, 0.0),  # differs from zero on dim 0: the members disagree
            "left_copy": (1.0001, 0.0),  # a near-duplicate of left
            "up": (0.0, 1.0),  # differs from zero on dim 1 only: the members agree
            # Fillers, each on a dimension of its own, a little apart on dim 0 (so scores differ).
            "f1": (0.1, 0.0, 1.0),
            "f2": (0.2, 0.0, 0.0, 1.0),
            "f3": (0.3, 0.0, 0.0, 0.0, 1.0),
            "f4": (0.4, 0.0, 0.0, 0.0, 0.0, 1.0),
        },
    )
    for a, b in (("f1", "f2"), ("f2", "f3"), ("f3", "f4")):  # the random phase is over
        _prefer(project, segs[a], segs[b])
    return project, segs


def _fresh(run: RewardModelRun) -> RewardModelRun:
    """The run as the task loads it (with its project as it is now)."""
    return RewardModelRun.objects.select_related("project").get(pk=run.pk)


def _pair(project, a, b) -> Pair | None:
    return Pair.objects.filter(project=project, segment_a__in=[a, b], segment_b__in=[a, b]).first()


def test_a_pair_the_ensemble_disagrees_on_is_served_before_one_it_agrees_on(active_project):
    project, s = active_project
    run = _disagreeing_run(project)
    random_pair = pair_create(project=project, segment_a=s["f1"], segment_b=s["f4"])  # unvoted: re-scored
    made = project_rescore(run=run)
    assert made > 0
    # Zero against left (or its copy, which is as good): the members disagree; zero against up: they agree.
    disagree = [p for p in (_pair(project, s["zero"], s["left"]), _pair(project, s["zero"], s["left_copy"])) if p]
    agree = _pair(project, s["zero"], s["up"])
    assert len(disagree) == 1 and agree is not None  # the second would ask the same question again
    disagree = disagree[0]
    assert disagree.priority > agree.priority >= 1.0  # both above random pairs (priority 0)
    random_pair.refresh_from_db()
    assert 1.0 <= random_pair.priority < disagree.priority  # the open random pair was re-scored too
    # A clip against its near-identical copy says nothing: never asked.
    assert _pair(project, s["left"], s["left_copy"]) is None
    # Pairs already labeled are not asked again.
    assert Pair.objects.filter(project=project, segment_a=s["f1"], segment_b=s["f2"]).count() == 1
    # What an annotator is handed first is the pair the ensemble disagrees on most.
    ada = make_user("ada")
    make_qualified(ada, project)
    first = pair_next_for(annotator=ada, project=project)
    assert first.pair_id == disagree.pk
    run.refresh_from_db()
    assert run.rescored_at is not None
    assert project_rescore(run=run) == 0  # a repeated task queues nothing more


def test_new_random_pairs_stay_behind_active_ones_overlap_pairs_are_spread_through_them_and_honeypots_come_early(
    active_project,
):
    project, s = active_project
    project.honeypot_rate = 0.25
    project.overlap_fraction = 0.2
    project.save()
    honeypot = pair_create(project=project, segment_a=s["f1"], segment_b=s["up"], kind=Pair.Kind.HONEYPOT)
    overlap = pair_create(project=project, segment_a=s["f2"], segment_b=s["up"], kind=Pair.Kind.OVERLAP)
    run = _disagreeing_run(project)
    assert project_rescore(run=run, batch=5) == 5
    active = sorted(
        Pair.objects.filter(project=project, kind="production", state="open").values_list("priority", flat=True)
    )
    assert len(active) == 5 and active[0] > 1.0
    overlap.refresh_from_db()
    # Spread through the active order: below its first pairs, above its last ones.
    assert active[0] < overlap.priority < active[-1], (overlap.priority, active)
    later = pair_create(project=project, segment_a=s["zero"], segment_b=s["up"])  # a random pair sampled afterwards
    project.max_live_leases = 10  # lease the whole queue to read its order
    project.save(update_fields=["max_live_leases"])
    ada = make_user("ada")
    make_qualified(ada, project)
    served = []
    while (lease := pair_next_for(annotator=ada, project=project)) is not None:
        served.append(lease.pair_id)
    assert len(served) == 8 and served[-1] == later.pk  # random pairs come after every active pair
    assert 1 <= served.index(overlap.pk) <= 5
    # The honeypot is not in the order: it comes on ada's schedule, within 2 / honeypot_rate - 1 pairs.
    assert served.index(honeypot.pk) <= 6


def test_queries_are_drawn_among_the_newest_rollouts_and_older_queued_ones_drop_behind_them(active_project):
    project, old = active_project  # one upload without a training step: the oldest
    early = _segments(project, {f"e{i}": (0.5 + 0.1 * i, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0) for i in range(4)},
                      training_step=1000, seed=1)  # fmt: skip
    late = _segments(project, {f"l{i}": (-0.5 - 0.2 * i, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0) for i in range(4)},
                     training_step=2000, seed=2)  # fmt: skip
    queued_before = pair_create(project=project, segment_a=old["zero"], segment_b=old["left"], priority=1.7)
    run = _disagreeing_run(project)
    before = set(Pair.objects.filter(project=project).values_list("pk", flat=True))
    assert project_rescore(run=_fresh(run), newest=6) > 0
    new = Pair.objects.filter(project=project).exclude(pk__in=before)
    newest = {s.pk for s in late.values()} | {early["e0"].pk, early["e1"].pk}  # step 2000 first, then step 1000
    assert new.exists()
    assert all(p.segment_a_id in newest and p.segment_b_id in newest for p in new)
    queued_before.refresh_from_db()
    assert queued_before.priority == 0.0  # asked for an older policy: behind every new query
    ada = make_user("ada")
    make_qualified(ada, project)
    first = pair_next_for(annotator=ada, project=project)
    assert first.pair_id in set(new.values_list("pk", flat=True))


def test_nothing_is_reordered_in_the_random_phase_or_for_random_projects(active_project):
    project, s = active_project
    project.random_phase_pairs = 10
    project.save()
    run = _disagreeing_run(project)
    assert project_in_random_phase(project=project)
    before = Pair.objects.filter(project=project).count()
    assert project_rescore(run=_fresh(run)) == 0
    assert Pair.objects.filter(project=project).count() == before
    run.refresh_from_db()
    assert run.rescored_at is None  # a later run may still re-score once the phase is over

    project.random_phase_pairs = 3
    project.selection_strategy = "random"
    project.save()
    assert project_in_random_phase(project=project)
    assert project_rescore(run=_fresh(run)) == 0

    project.selection_strategy = "active"
    project.save()
    assert not project_in_random_phase(project=project)
    assert project_rescore(run=_fresh(run)) > 0


def test_only_the_newest_ensemble_reorders_and_one_model_has_nothing_to_disagree_on(active_project):
    project, _ = active_project
    older = _disagreeing_run(project)
    newer = _disagreeing_run(project)
    assert project_rescore(run=older) == 0
    single = _disagreeing_run(project, ensemble_size=1)
    assert project_rescore(run=single) == 0
    RewardModelRun.objects.filter(pk=single.pk).delete()
    assert project_rescore(run=newer) > 0


def _retrain_project(n_preferences: int):
    from annotation.media.trajectories import trajectory_rollout

    project = make_project(name=f"Retrain {secrets.token_hex(2)}", retrain_every=5)
    trajectory_rollout(project=project, policy="random", steps=300, seed=0)
    trajectory_rollout(project=project, policy="gait", steps=300, seed=0)
    make_oracle_preferences(project, n_preferences, seed=1)
    return project


def _finished_run(project, *, n_preferences: int, status="succeeded", **fields):
    return RewardModelRun.objects.create(
        project=project, status=status, n_preferences=n_preferences, finished_at=timezone.now(),
        error="boom" if status == "failed" else "", bundle_path="bundles/x" if status == "succeeded" else "", **fields,
    )  # fmt: skip


def test_retraining_starts_after_retrain_every_new_preferences_and_not_before():
    project = _retrain_project(20)
    last = _finished_run(project, n_preferences=20, ensemble_size=2, hyperparameters={"max_epochs": 7, "seed": 3})
    assert retrain_due_projects() == 0
    make_oracle_preferences(project, 4, seed=2)  # 4 new: one short
    assert projects_due_for_retraining() == [] and retrain_due_projects() == 0
    make_oracle_preferences(project, 1, seed=3)  # the 5th
    assert retrain_due_projects() == 1
    run = RewardModelRun.objects.filter(project=project).exclude(pk=last.pk).get()
    assert run.status == RewardModelRun.Status.QUEUED
    assert (run.architecture, run.ensemble_size, run.hyperparameters) == ("mlp", 2, {"max_epochs": 7, "seed": 3})
    assert run.n_preferences == 25
    assert retrain_due_projects() == 0  # one run at a time


def test_a_failed_retraining_waits_for_new_preferences_and_off_means_off():
    project = _retrain_project(20)
    _finished_run(project, n_preferences=10)
    _finished_run(project, n_preferences=20, status="failed")  # tried at 20 and failed
    assert retrain_due_projects() == 0  # not retried in a loop
    make_oracle_preferences(project, 5, seed=4)
    assert retrain_due_projects() == 1

    never = _retrain_project(30)
    never.retrain_every = 0
    never.save()
    _finished_run(never, n_preferences=0)
    untrained = _retrain_project(30)  # no run by hand yet: nothing to copy
    assert untrained and retrain_due_projects() == 0


def test_retraining_goes_on_from_a_run_that_trained_on_from_its_predecessor():
    project = _retrain_project(20)
    first = _finished_run(project, n_preferences=10)
    continued = _finished_run(
        project,
        n_preferences=20,
        ensemble_size=2,
        init_from=first,
        hyperparameters={"head_only": False, "max_epochs": 5},
    )
    make_oracle_preferences(project, 5, seed=5)
    assert retrain_due_projects() == 1
    run = RewardModelRun.objects.filter(project=project, status="queued").get()
    assert run.init_from == continued and run.hyperparameters == {"head_only": False, "max_epochs": 5}
    RewardModelRun.objects.filter(pk=run.pk).delete()

    # A head-only fine-tune is followed by a fresh run with its other settings, as before.
    RewardModelRun.objects.filter(pk=continued.pk).update(hyperparameters={"head_only": True, "seed": 4})
    assert retrain_due_projects() == 1
    run = RewardModelRun.objects.filter(project=project, status="queued").get()
    assert run.init_from is None and run.hyperparameters == {"seed": 4}


def test_the_beat_checks_for_retraining_every_few_minutes():
    from config.celery import app

    entry = next(e for e in app.conf.beat_schedule.values() if e["task"] == "reward_models.tasks.retrain_check")
    assert entry["schedule"] <= 600


def _vision_run(project, segments) -> tuple[RewardModelRun, dict]:
    """A finished frozen-encoder ResNet-18 run of two members, and each segment's clip frames.

    Every clip gets frames of its own (a colour and a bar at a segment-specific place), so the
    members' returns differ from segment to segment; which pairs they disagree on is whatever
    the random heads make of the embeddings, computed again by the test.
    """
    from django.core.files.base import ContentFile
    from django.core.files.storage import default_storage

    from annotation.models import Clip
    from reward_models.ml.models import ResNetEncoder, VisionHead

    frames = {}
    for i, seg in enumerate(segments):
        f = np.zeros((4, 32, 32, 3), np.uint8)
        f[..., i % 3] = 40 + 25 * i
        f[:, 4 * i : 4 * i + 3, :, :] = 255
        buf = io.BytesIO()
        np.save(buf, f)
        name = default_storage.save(f"test-frames/{seg.pk}.npy", ContentFile(buf.getvalue()))
        Clip.objects.filter(segment=seg).update(frames=name, n_frames=4, width=32, height=32)
        frames[seg.pk] = f
    torch.manual_seed(5)
    encoder, members = ResNetEncoder().eval(), [VisionHead(hidden=16), VisionHead(hidden=16)]
    run = RewardModelRun.objects.create(
        project=project, architecture="resnet18", encoder_mode="frozen", ensemble_size=2,
        status=RewardModelRun.Status.SUCCEEDED, finished_at=timezone.now(), usable=True,
    )  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:
        directory = save_bundle(
            Path(tmp), model=Ensemble(members), normalization=RewardNormalization(0.0, 1.0, 1), encoder=encoder
        )
        RewardModelRun.objects.filter(pk=run.pk).update(**bundle_store(run=run, directory=directory))
    run.refresh_from_db()
    with torch.no_grad():
        returns = {pk: [float(m(encoder(torch.as_tensor(f))).sum()) for m in members] for pk, f in frames.items()}
    return run, returns


def test_a_vision_run_reorders_the_queue_by_its_members_disagreement_on_the_clip_frames(active_project):
    project, s = active_project
    segments = list(s.values())
    run, returns = _vision_run(project, segments)

    def variance(pair) -> float:
        ra, rb = returns[pair.segment_a_id], returns[pair.segment_b_id]
        p = [0.05 + 0.9 / (1 + np.exp(-(a - b))) for a, b in zip(ra, rb, strict=True)]
        return float(np.var(p))

    before = set(Pair.objects.filter(project=project).values_list("pk", flat=True))
    assert project_rescore(run=_fresh(run)) > 0
    queued = list(Pair.objects.filter(project=project).exclude(pk__in=before))
    assert len(queued) >= 3 and all(p.priority >= 1.0 for p in queued)
    # The queue's order is the members' disagreement on those frames, computed here independently.
    by_priority = sorted(queued, key=lambda p: -p.priority)
    assert [p.pk for p in by_priority] == [p.pk for p in sorted(queued, key=lambda p: -variance(p))]
    assert max(queued, key=variance).priority == pytest.approx(2.0)  # the top candidate is the most contested
    ada = make_user("ada")
    make_qualified(ada, project)
    assert pair_next_for(annotator=ada, project=project).pair_id == by_priority[0].pk
