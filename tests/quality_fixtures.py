"""Projects with simulated annotators of known accuracy, made through the real lease and submit services."""

import uuid
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from annotation.access.roles import ANNOTATOR, PROJECT_MANAGER
from annotation.labeling.judging import judgement_submit
from annotation.labeling.leasing import pair_next_for
from annotation.labeling.pairs import pair_create
from annotation.models import Pair, Project
from qualification.models import GoldPair, Honeypot
from qualification.services import gold_pair_create

from factories import judgements_backdate, make_project, make_qualified, make_ready_segments, make_user

ANSWERS = ("a", "b", "equal")


def to_screen(segment_choice: str, *, left_is_a: bool) -> str:
    """The key an annotator presses for an answer in segment terms."""
    if segment_choice == "a":
        return "left" if left_is_a else "right"
    if segment_choice == "b":
        return "right" if left_is_a else "left"
    return segment_choice


@dataclass
class SimAnnotator:
    """A simulated annotator: right with probability ``accuracy``, else a uniformly random other answer.

    ``accuracy=None`` answers uniformly at random among A, B and equal.
    """

    user: object
    accuracy: float | None
    decision_ms: Callable[[np.random.Generator], int] = lambda rng: int(rng.integers(2500, 6000))
    cant_tell: float = 0.0
    left_bias: float = 0.0  # chance of pressing "left" whatever is shown
    answers: list = field(default_factory=list)

    def answer(self, truth: str, *, left_is_a: bool, rng: np.random.Generator) -> str:
        """The screen key pressed for a pair whose right answer (segment terms) is ``truth``."""
        if self.cant_tell and rng.random() < self.cant_tell:
            return "cant_tell"
        if self.left_bias and rng.random() < self.left_bias:
            return "left"
        if self.accuracy is None:
            choice = ANSWERS[int(rng.integers(3))]
        elif rng.random() < self.accuracy:
            choice = truth
        else:
            others = [c for c in ANSWERS if c != truth]
            choice = others[int(rng.integers(len(others)))]
        return to_screen(choice, left_is_a=left_is_a)


def simulate_work(
    *, project: Project, annotators: list[SimAnnotator], truth: Callable[[int], str], rng: np.random.Generator
) -> int:
    """Annotators take turns asking for a pair and answering it until nothing is left for anyone; returns judgements.

    Paused annotators (a honeypot check) simply stop getting work.
    """
    from annotation.core.errors import NotAllowed

    done = 0
    active = list(annotators)
    while active:
        still = []
        for sim in active:
            try:
                lease = pair_next_for(annotator=sim.user, project=project)
            except NotAllowed:
                continue
            if lease is None:
                continue
            key = sim.answer(truth(lease.pair_id), left_is_a=lease.left_is_a, rng=rng)
            judgement_submit(
                annotator=sim.user, assignment_token=lease.token, choice=key, client_id=uuid.uuid4(),
                decision_ms=sim.decision_ms(rng),
            )  # fmt: skip
            sim.answers.append((lease.pair_id, key, lease.left_is_a))
            done += 1
            still.append(sim)
        active = still
    return done


@dataclass
class QualityProject:
    """A seeded project and what the simulation knew."""

    project: Project
    pm: object
    annotators: list[SimAnnotator]
    truth: dict[int, str]
    gold: list[GoldPair]


def build_quality_project(
    *,
    seed: int = 0,
    n_pairs: int = 40,
    accuracies: tuple[float | None, ...] = (0.95, 0.95, 0.95, None),
    specs: list[dict] | None = None,
    n_gold: int = 6,
    n_segments: int = 24,
    project_fields: dict | None = None,
    pm_username: str = "pm",
    spread_days: int = 0,
) -> QualityProject:
    """A project with ready clips, gold pairs, work pairs with honeypots mixed in, and simulated annotators' votes.

    Truth per pair: A or B at random (about one in ten equal); honeypots answer to their gold pair.
    """
    from qualification.honeypots import pairs_sample_with_honeypots

    rng = np.random.default_rng(seed)
    specs = specs or [{"accuracy": a} for a in accuracies]
    fields = {"votes_per_pair": 3, "overlap_fraction": 0.3, "overlap_votes": min(5, len(specs)), "honeypot_rate": 0.1,
              "honeypot_min_count": 50, "price_per_comparison": "0.0500"}  # fmt: skip
    fields.update(project_fields or {})
    project = make_project(**fields)
    segments = make_ready_segments(project, n_segments, seed=seed)
    gold = []
    for i in range(n_gold):
        gold.append(
            gold_pair_create(
                project=project, segment_a=segments[2 * i], segment_b=segments[2 * i + 1], correct="a" if i % 2 else "b",
                explanation="The obvious one.", use="honeypot",
            )
        )  # fmt: skip
    pairs_sample_with_honeypots(project=project, n=n_pairs, rng=rng)
    truth = {}
    for pair in Pair.objects.filter(project=project).exclude(kind=Pair.Kind.GOLD):
        draw = rng.random()
        truth[pair.pk] = "equal" if draw < 0.1 else ("a" if draw < 0.55 else "b")
    for hp in Honeypot.objects.filter(pair__project=project).select_related("gold"):
        truth[hp.pair_id] = hp.gold.correct
    sims = []
    for i, spec in enumerate(specs):
        spec = dict(spec)
        user = make_user(spec.pop("username", f"{pm_username}-ann{i + 1}"), role=ANNOTATOR)
        make_qualified(user, project)
        sims.append(SimAnnotator(user=user, **spec))
    simulate_work(project=project, annotators=sims, truth=truth.__getitem__, rng=rng)
    if spread_days:
        spread_over_days(project=project, days=spread_days, rng=rng)
    pm = make_user(pm_username, role=PROJECT_MANAGER)
    return QualityProject(project=project, pm=pm, annotators=sims, truth=truth, gold=gold)


def spread_over_days(*, project: Project, days: int, rng: np.random.Generator) -> None:
    """Give the project's judgements (in the order they were made) times spread over the last ``days`` days.

    In a test, every judgement of one transaction has the same now(); this makes throughput
    and alpha per day say something. Honeypot answers follow their judgements.
    """
    from datetime import timedelta

    from django.utils import timezone

    from annotation.models import Judgement
    from qualification.models import HoneypotAnswer

    judgements = list(Judgement.objects.filter(pair__project=project).order_by("id"))
    if not judgements:
        return
    start = timezone.now().replace(minute=0, second=0, microsecond=0) - timedelta(days=days)
    span = days * 24 * 3600
    offsets = np.sort(rng.uniform(0, span, size=len(judgements)))
    for j, offset in zip(judgements, offsets, strict=True):
        j.created_at = start + timedelta(seconds=float(offset))
    judgements_backdate({j.pk: j.created_at for j in judgements})
    answers = list(HoneypotAnswer.objects.filter(project=project).select_related("judgement"))
    for a in answers:
        a.created_at = a.judgement.created_at
    HoneypotAnswer.objects.bulk_update(answers, ["created_at"])


def extra_pair(project: Project, segments, kind: str = Pair.Kind.PRODUCTION) -> Pair:
    """One more pair of the given kind on two of the segments."""
    return pair_create(project=project, segment_a=segments[0], segment_b=segments[1], kind=kind)
