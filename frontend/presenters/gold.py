"""The gold pool page: the pool health check, the gold pairs of each pool with their use, and the clips a new pair may use."""

from annotation.models import Clip, Project
from frontend.forms import GoldPairForm, GoldReuseForm
from qualification.models import GoldPair
from qualification.selectors import (
    GOLD_CLIP_CHOICES_MAX,
    GoldPairUse,
    gold_clip_choices,
    gold_clip_reuse_for,
    gold_pairs_with_use,
    gold_pool_health,
)

#: The side each stored answer is on when the pair is shown as made (segment A on the left).
ANSWER_SHOWN = {"a": "left", "b": "right", "equal": "about equal"}


def clip_label_parts(clip: Clip, uses: int = 0) -> list[str]:
    """How the page names a clip, in parts: its id, its trajectory's policy, its time span and true return."""
    seg = clip.segment
    traj = seg.trajectory
    fps = clip.fps or 1
    parts = [f"Clip {clip.pk}", traj.policy_name or traj.get_source_display()]
    parts.append(f"{seg.start / fps:.1f}–{(seg.start + seg.length) / fps:.1f} s")
    if seg.true_return is not None:
        parts.append(f"return {seg.true_return:.1f}")
    if uses:
        parts.append(f"in {uses} gold pair{'s' if uses != 1 else ''}")
    return parts


def clip_label(clip: Clip, uses: int = 0) -> str:
    """The clip's name as one line (the clip selects)."""
    return " · ".join(clip_label_parts(clip, uses))


def clip_choices(*, project: Project) -> tuple[list, dict[str, Clip], int]:
    """Choices for the clip selects, grouped by trajectory; the clips by id (as sent); how many are used up."""
    free, used_up = gold_clip_choices(project=project)
    groups: dict[str, list[tuple[str, str]]] = {}
    by_id = {}
    for clip, uses in free:
        traj = clip.segment.trajectory
        group = f"Trajectory {traj.pk} · {traj.policy_name or traj.get_source_display()}"
        groups.setdefault(group, []).append((str(clip.pk), clip_label(clip, uses)))
        by_id[str(clip.pk)] = clip
    return list(groups.items()), by_id, used_up


def gold_page_context(
    *, project: Project, form: GoldPairForm | None = None, reuse_form: GoldReuseForm | None = None
) -> dict:
    """Everything the gold page shows: health per pool with warnings, the pairs by pool and retired, the form."""
    choices, clips, used_up = clip_choices(project=project)
    if form is None:
        form = gold_pair_form(project=project, choices=choices)
    health = {h.use: h for h in gold_pool_health(project=project)}
    rows = gold_pairs_with_use(project=project)
    pools = []
    for use, label in GoldPair.Use.choices:
        pools.append(
            {
                "use": use,
                "label": label,
                "health": health[use],
                "rows": [_row(r) for r in rows if r.gold.use == use and r.gold.active],
            }
        )
    reuse = gold_clip_reuse_for(project=project)
    return {
        "project": project,
        "pools": pools,
        "health_rows": [{"health": p["health"], "link": f"#pool-{p['use']}"} for p in pools],
        "cues": pools[0]["health"].cues,
        "retired": [_row(r) for r in rows if not r.gold.active],
        "form": form,
        "reuse_form": reuse_form or GoldReuseForm(initial={"gold_clip_reuse": reuse}),
        "gold_clip_reuse": reuse,
        "free_clips": len(clips),
        "used_up_clips": used_up,
        "clips_capped": len(clips) >= GOLD_CLIP_CHOICES_MAX,
        "clip_choices_max": GOLD_CLIP_CHOICES_MAX,
    }


def gold_pair_form(*, project: Project, data=None, choices: list | None = None) -> GoldPairForm:
    """The new-gold-pair form with this project's usable clips and the two pools."""
    if choices is None:
        choices = clip_choices(project=project)[0]
    return GoldPairForm(
        data,
        clip_choices=choices,
        pools=GoldPair.Use.choices,
        initial={"use": GoldPair.Use.QUALIFICATION},
    )


def _row(r: GoldPairUse) -> dict:
    pair = r.gold.pair
    clip_a, clip_b = getattr(pair.segment_a, "clip", None), getattr(pair.segment_b, "clip", None)
    return {
        "use": r,
        "gold": r.gold,
        "a": clip_a,
        "b": clip_b,
        "a_parts": clip_label_parts(clip_a) if clip_a else [f"segment {pair.segment_a_id}"],
        "b_parts": clip_label_parts(clip_b) if clip_b else [f"segment {pair.segment_b_id}"],
        "answer": ANSWER_SHOWN[r.gold.correct],
        "playable": bool(
            clip_a and clip_b and clip_a.status == Clip.Status.READY and clip_b.status == Clip.Status.READY
        ),
    }
