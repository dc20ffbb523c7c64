"""Read-side queries of qualification: gold pools and their health, pass rates and honeypot accuracy for the PM dashboard, test items' media."""

import math
from collections import Counter
from dataclasses import dataclass

import numpy as np
from django.db.models import Count, F, Q, QuerySet

from annotation.core.cache import TtlCache
from annotation.media.clips import clip_frames
from annotation.media.presentations import FILES, MediaGrant, side_file_name
from annotation.models import Assignment, Clip, Membership, Project
from qualification.models import GoldPair, GoldPoolSettings, HoneypotAnswer, QualificationAttempt, QualificationItem

#: gold_clip_reuse of a project without a GoldPoolSettings row.
DEFAULT_GOLD_CLIP_REUSE = GoldPoolSettings._meta.get_field("gold_clip_reuse").default


def gold_clip_reuse_for(*, project: Project) -> int:
    """How many gold pairs one clip of the project may appear in."""
    value = GoldPoolSettings.objects.filter(project=project).values_list("gold_clip_reuse", flat=True).first()
    return DEFAULT_GOLD_CLIP_REUSE if value is None else value


def gold_clip_uses(*, project: Project, segment_ids: list[int] | None = None) -> dict[int, int]:
    """How many gold pairs (both pools, active or not) each segment's clip is in, by segment id."""
    rows = GoldPair.objects.filter(pair__project=project)
    if segment_ids is not None:
        rows = rows.filter(Q(pair__segment_a__in=segment_ids) | Q(pair__segment_b__in=segment_ids))
    uses: Counter[int] = Counter()
    for a, b in rows.values_list("pair__segment_a_id", "pair__segment_b_id"):
        uses[a] += 1
        uses[b] += 1
    return dict(uses) if segment_ids is None else {s: uses[s] for s in segment_ids if uses[s]}


def gold_pool_ready(*, project: Project, use: str) -> QuerySet[GoldPair]:
    """The active gold pairs of one pool (qualification or honeypot) whose two clips are rendered."""
    return GoldPair.objects.filter(
        pair__project=project,
        use=use,
        active=True,
        pair__segment_a__clip__status=Clip.Status.READY,
        pair__segment_b__clip__status=Clip.Status.READY,
    )


@dataclass(frozen=True)
class GoldPairUse:
    """A gold pair with how much it was used: test items served and answered, honeypots served and answered."""

    gold: GoldPair
    served: int
    """Test items shown (qualification pool) or honeypot pairs leased (honeypot pool)."""
    answered: int
    right: int

    @property
    def accuracy(self) -> float | None:
        """Share of answers that were right."""
        return self.right / self.answered if self.answered else None


def gold_pairs_with_use(*, project: Project) -> list[GoldPairUse]:
    """Every gold pair of the project, retired ones included (newest first), with its use so far."""
    golds = list(
        GoldPair.objects.filter(pair__project=project)
        .select_related("pair__segment_a__clip", "pair__segment_b__clip", "pair__segment_a__trajectory",
                        "pair__segment_b__trajectory", "created_by", "retired_by")
        .order_by("-pk")
    )  # fmt: skip
    ids = [g.pk for g in golds]
    items = {
        row["gold_id"]: row
        for row in QualificationItem.objects.filter(gold_id__in=ids)
        .values("gold_id")
        .annotate(
            served=Count("id", filter=Q(served_at__isnull=False)),
            answered=Count("id", filter=Q(attempt__submitted_at__isnull=False) & ~Q(choice="")),
            right=Count("id", filter=Q(correct=True)),
        )
    }
    honeypots = {
        row["gold_id"]: row
        for row in Assignment.objects.filter(pair__honeypot__gold_id__in=ids)
        .values(gold_id=F("pair__honeypot__gold_id"))
        .annotate(served=Count("id"))
    }
    answers = {
        row["gold_id"]: row
        for row in HoneypotAnswer.objects.filter(honeypot__gold_id__in=ids)
        .values(gold_id=F("honeypot__gold_id"))
        .annotate(answered=Count("id"), right=Count("id", filter=Q(correct=True)))
    }
    result = []
    for g in golds:
        if g.use == GoldPair.Use.QUALIFICATION:
            row = items.get(g.pk, {})
            served, answered, right = row.get("served", 0), row.get("answered", 0), row.get("right", 0)
        else:
            row = answers.get(g.pk, {})
            served, answered, right = (
                honeypots.get(g.pk, {}).get("served", 0),
                row.get("answered", 0),
                row.get("right", 0),
            )
        result.append(GoldPairUse(gold=g, served=served, answered=answered, right=right))
    return result


#: Most clips the gold page offers to pick from.
GOLD_CLIP_CHOICES_MAX = 600


def gold_clip_choices(*, project: Project) -> tuple[list[tuple[Clip, int]], int]:
    """The project's rendered clips a new gold pair may use (in fewer than gold_clip_reuse gold pairs).

    Returns (clip, gold pairs it is in) in trajectory and time order, at most GOLD_CLIP_CHOICES_MAX,
    and how many rendered clips are used up.
    """
    limit = gold_clip_reuse_for(project=project)
    uses = gold_clip_uses(project=project)
    clips = (
        Clip.objects.filter(segment__project=project, status=Clip.Status.READY)
        .select_related("segment__trajectory")
        .order_by("segment__trajectory_id", "segment__start")
    )
    free, used_up = [], 0
    for clip in clips:
        n = uses.get(clip.segment_id, 0)
        if n >= limit:
            used_up += 1
        elif len(free) < GOLD_CLIP_CHOICES_MAX:
            free.append((clip, n))
    return free, used_up


def honeypot_accuracy_by_annotator(*, project: Project) -> dict[int, tuple[int, int]]:
    """Every honeypot answer on the project so far, per annotator id: (answered, correct)."""
    rows = (
        HoneypotAnswer.objects.filter(project=project)
        .values("annotator_id")
        .annotate(n=Count("id"), right=Count("id", filter=Q(correct=True)))
        .values_list("annotator_id", "n", "right")
    )
    return {uid: (n, right) for uid, n, right in rows}


def qualification_figures(*, project: Project) -> dict[str, int]:
    """Submitted and passed attempts, annotators who tried, who passed, and who were admitted."""
    rows = QualificationAttempt.objects.filter(project=project, submitted_at__isnull=False).aggregate(
        n_submitted=Count("id"),
        n_passed=Count("id", filter=Q(passed=True)),
        n_annotators=Count("annotator", distinct=True),
        n_annotators_passed=Count("annotator", filter=Q(passed=True), distinct=True),
        n_first_tries=Count("id", filter=Q(number=1)),
        n_first_tries_passed=Count("id", filter=Q(number=1, passed=True)),
    )
    attempts = {key.removeprefix("n_"): value for key, value in rows.items()}
    members = Membership.objects.filter(project=project, role=Membership.Role.ANNOTATOR).aggregate(
        admitted=Count("id"), qualified=Count("id", filter=Q(qualified_at__isnull=False))
    )
    return {**attempts, **members}


# --- Pool health: can a pool be passed without watching? -------------------------------------------------------

#: A cue that picks the right side (or, inverted, the wrong side) more often than this share of pairs is informative.
CUE_WARN_ACCURACY = 0.65
#: Pairs a cue must decide before its share is judged.
CUE_MIN_PAIRS = 10
#: A bot following one cue may pass at most this often (over all allowed attempts) before the pool is flagged.
CUE_WARN_PASS_CHANCE = 0.01
#: Honeypot pairs wanted, at least: an annotator's first two checks (2 x honeypot_min_count answers) can all differ.
HONEYPOT_POOL_MIN = 10

_motion_cache = TtlCache(ttl=3600, size=20_000)


def pass_chance_at_accuracy(*, accuracy: float, size: int, pass_mark: float, attempts: int) -> float:
    """Chance that answering each item right with probability ``accuracy`` passes within ``attempts`` tries.

    A test of ``size`` items passes with a share strictly above ``pass_mark``; items are taken as
    independent draws (binomial), which slightly overstates the chance of a draw without replacement.
    """
    need = math.floor(pass_mark * size) + 1
    p = min(max(accuracy, 0.0), 1.0)
    once = sum(math.comb(size, k) * p**k * (1 - p) ** (size - k) for k in range(need, size + 1))
    return 1 - (1 - once) ** max(attempts, 1)


def clip_motion(*, clip: Clip) -> float | None:
    """Mean absolute difference between consecutive frames of the clip's small frame array (0-255), or None."""
    if not clip.frames:
        return None
    key = (clip.pk, clip.frames.name)
    value = _motion_cache.get(key)
    if value is None:
        try:
            frames = clip_frames(clip=clip).astype(np.int16)
        except (OSError, ValueError):
            return None
        value = float(np.abs(np.diff(frames, axis=0)).mean()) if len(frames) > 1 else 0.0
        _motion_cache.put(key, value)
    return value


def clip_file_size(*, clip: Clip) -> int | None:
    """Bytes of the clip's stored video, or None when it has none."""
    if not clip.video:
        return None
    try:
        return clip.video.size
    except OSError:
        return None


@dataclass(frozen=True)
class CueCheck:
    """How often a simple cue, read without watching, picks a pool's right answer."""

    name: str
    """What the cue does, e.g. "larger file"."""
    decided: int
    """Pairs with an A/B answer on which the cue picks a side (ties and "about equal" answers left out)."""
    right: int
    """Of those, how many the cue gets right."""
    pass_chance: float
    """Chance that a bot following the cue (or its opposite, whichever is better) passes within the allowed attempts."""

    @property
    def accuracy(self) -> float | None:
        """Share of decided pairs the cue gets right."""
        return self.right / self.decided if self.decided else None

    @property
    def informative(self) -> bool:
        """The cue (or its opposite) picks the answer too often, or a bot following it could pass."""
        acc = self.accuracy
        if acc is None:
            return False
        lopsided = self.decided >= CUE_MIN_PAIRS and abs(acc - 0.5) > CUE_WARN_ACCURACY - 0.5
        return lopsided or self.pass_chance >= CUE_WARN_PASS_CHANCE


@dataclass(frozen=True)
class PoolHealth:
    """One gold pool's health: its size against what it must hold, clip reuse, and the cues that give answers away."""

    use: str
    label: str
    size: int
    """Active gold pairs with both clips rendered."""
    needed: int
    """Pairs the pool should hold: test size x allowed attempts (qualification), or twice honeypot_min_count (at least 10)."""
    max_clip_reuse: int
    """Most gold pairs (both pools) any clip of this pool is in."""
    reused_clips: int
    """Clips of this pool that are in more than one gold pair."""
    cues: tuple[CueCheck, ...]
    warnings: tuple[str, ...]

    @property
    def ok(self) -> bool:
        """No warning."""
        return not self.warnings


def _cue(name: str, picks: list[tuple[str | None, str]], *, project: Project, attempts: int) -> CueCheck:
    """Score a cue from (side it picks or None, correct answer) per pair."""
    decided = [(pick, correct) for pick, correct in picks if pick is not None and correct in ("a", "b")]
    right = sum(pick == correct for pick, correct in decided)
    accuracy = right / len(decided) if decided else 0.5
    chance = pass_chance_at_accuracy(
        accuracy=max(accuracy, 1 - accuracy),
        size=project.qualification_size,
        pass_mark=project.qualification_pass_mark,
        attempts=attempts,
    )
    return CueCheck(name=name, decided=len(decided), right=right, pass_chance=chance)


def _larger(a: float | None, b: float | None) -> str | None:
    if a is None or b is None or a == b:
        return None
    return "a" if a > b else "b"


def gold_pool_health(*, project: Project) -> tuple[PoolHealth, ...]:
    """The health of the project's qualification and honeypot pools, for the PM dashboard.

    For each pool: its size against what it must hold, how often its clips repeat across gold
    pairs, and how often cues read without watching pick the right side: the larger video file
    (stored sizes), more motion (mean frame difference of the clip's frame array) and "not the
    clip that repeats". A cue that is right (or wrong) in more than 65% of pairs, or that a bot
    could follow to pass within the allowed attempts with a chance of 1% or more, is a warning.
    """
    uses = gold_clip_uses(project=project)
    limit = gold_clip_reuse_for(project=project)
    result = []
    for use, label in GoldPair.Use.choices:
        golds = list(
            gold_pool_ready(project=project, use=use).select_related("pair__segment_a__clip", "pair__segment_b__clip")
        )
        if use == GoldPair.Use.QUALIFICATION:
            needed, attempts = (
                project.qualification_size * project.qualification_max_attempts,
                project.qualification_max_attempts,
            )
        else:
            needed, attempts = max(HONEYPOT_POOL_MIN, 2 * project.honeypot_min_count), 1
        clips = {s for g in golds for s in (g.pair.segment_a_id, g.pair.segment_b_id)}
        max_reuse = max((uses.get(s, 0) for s in clips), default=0)
        reused = sum(uses.get(s, 0) > 1 for s in clips)
        size_picks, motion_picks, repeat_picks = [], [], []
        for g in golds:
            clip_a, clip_b = g.pair.segment_a.clip, g.pair.segment_b.clip
            size_picks.append((_larger(clip_file_size(clip=clip_a), clip_file_size(clip=clip_b)), g.correct))
            motion_picks.append((_larger(clip_motion(clip=clip_a), clip_motion(clip=clip_b)), g.correct))
            # The clip that repeats (is in more gold pairs) picked as the loser: the other one wins.
            ua, ub = uses.get(g.pair.segment_a_id, 0), uses.get(g.pair.segment_b_id, 0)
            repeat_picks.append((_larger(ub, ua), g.correct))
        cues = (
            _cue("larger file", size_picks, project=project, attempts=attempts),
            _cue("more motion", motion_picks, project=project, attempts=attempts),
            _cue("the clip that does not repeat", repeat_picks, project=project, attempts=attempts),
        )
        warnings = []
        if len(golds) < needed:
            warnings.append(
                f"{len(golds)} pair{'' if len(golds) == 1 else 's'}; {needed} are needed"
                + (
                    f" ({project.qualification_size} items x {project.qualification_max_attempts} attempts) "
                    "so that retries need not repeat items."
                    if use == GoldPair.Use.QUALIFICATION
                    else " so that an annotator's recent honeypots need not repeat."
                )
            )
        if max_reuse > limit:
            warnings.append(
                f"A clip is in {max_reuse} gold pairs (the limit is {limit}): make new pairs from unused clips."
            )
        elif reused:
            warnings.append(f"{reused} clips are in more than one gold pair: a clip seen twice may give answers away.")
        for cue in cues:
            if cue.informative:
                warnings.append(
                    f'"{cue.name}" picks the right side in {cue.right} of {cue.decided} pairs '
                    f"({cue.accuracy:.0%}); a bot following it passes with a {cue.pass_chance:.1%} chance. "
                    "Add pairs where it points the wrong way."
                )
        result.append(
            PoolHealth(
                use=use,
                label=label,
                size=len(golds),
                needed=needed,
                max_clip_reuse=max_reuse,
                reused_clips=reused,
                cues=cues,
                warnings=tuple(warnings),
            )
        )
    return tuple(result)


def item_media_name(*, grant: MediaGrant, user) -> str | None:
    """The stored name a test item's grant opens: the user's served, unanswered item of an open attempt."""
    field = FILES[grant.file]
    row = (
        QualificationItem.objects.filter(
            token=grant.holder,
            attempt__annotator_id=user.pk,
            attempt__submitted_at__isnull=True,
            served_at__isnull=False,
            answered_at__isnull=True,
            attempt__project__memberships__user_id=user.pk,
            attempt__project__memberships__status__in=[Membership.Status.ACTIVE, Membership.Status.PAUSED],
        )
        .values_list("left_is_a", f"gold__pair__segment_a__clip__{field}", f"gold__pair__segment_b__clip__{field}")
        .first()
    )
    if row is None:
        return None
    left_is_a, a, b = row
    return side_file_name(left_is_a=left_is_a, side=grant.side, names={"a": a, "b": b}) or None
