"""The demo project: HalfCheetah trajectories from four policies, gold pools with hard negatives, pairs, a sign-up link."""

import io
from collections.abc import Callable
from dataclasses import replace

import numpy as np

from annotation.access.invitations import invitation_create
from annotation.media.trajectories import trajectory_create_from_upload, trajectory_rollout
from annotation.models import Clip, Invitation, Pair, Project, Segment, Trajectory
from annotation.sim.policies import GAITS, BackwardGaitPolicy, GaitPolicy
from annotation.sim.rollout import rollout, to_npz_bytes
from qualification.honeypots import pairs_sample_with_honeypots
from qualification.models import GoldPair
from qualification.selectors import gold_clip_uses
from qualification.services import gold_pair_create

DEMO_PROJECT_NAME = "HalfCheetah: run forward smoothly"
DEMO_CRITERION = "runs forward (to the right) faster and more smoothly"
DEMO_INSTRUCTIONS = """\
You will see two short clips of a simulated cheetah robot side by side.

**Pick the clip where the cheetah runs forward (to the right) faster and more smoothly.**

- Forward progress matters most: a cheetah that moves right beats one that stays put or goes backwards.
- Between two that move forward, prefer the steadier, less flailing gait.
- Flipping over or thrashing in place is bad behaviour.
- If both are about as good, answer *about equal*. If you really cannot judge (for example both clips are
  nearly identical or unclear), answer *can't tell*.

Keys: **←** left is better · **→** right is better · **↓** or **=** about equal · **x** can't tell.
"""
#: (policy, seed, steps) of each demo trajectory; HalfCheetah steps at 20 Hz, so 300 steps are 15 s, ten 1.5 s
#: segments. "gait" runs forward fast, "slow gait" forward slowly, "backwards gait" backwards fast (a hard
#: negative: more motion, longer travel, a larger file, and worse), "random" flails in place.
DEMO_ROLLOUTS: tuple[tuple[str, int, int], ...] = (
    *[("random", seed, 300) for seed in range(3)],
    *[("gait", seed, 300) for seed in range(3)],
    *[("slow gait", seed, 300) for seed in range(4)],
    *[("backwards gait", seed, 360) for seed in range(2)],
)
DEMO_STEPS = 300
#: The slow forward gait: the demo gait at a third of its amplitude (about 0.3 m/s against 2.2 m/s).
SLOW_GAIT_SCALE = 0.35


def _demo_policy(kind: str, env_id: str):
    """The pure policy object of a demo rollout kind that trajectory_rollout does not name."""
    if kind == "slow gait":
        base = GAITS[env_id]
        return GaitPolicy(env_id, params=replace(base, amplitude=tuple(SLOW_GAIT_SCALE * a for a in base.amplitude)))
    if kind == "backwards gait":
        return BackwardGaitPolicy(env_id)
    raise ValueError(f"unknown demo policy {kind!r}")


def _demo_rollout(*, project: Project, kind: str, seed: int, steps: int) -> Trajectory:
    """Roll out one demo trajectory and store it (cut into segments, clips queued) like any rollout."""
    if kind in ("random", "gait"):
        return trajectory_rollout(project=project, policy=kind, steps=steps, seed=seed)
    arrays = rollout(project.environment, _demo_policy(kind, project.environment), steps=steps,
                     rng=np.random.default_rng(seed))  # fmt: skip
    return trajectory_create_from_upload(
        project=project,
        fileobj=io.BytesIO(to_npz_bytes(arrays)),
        source=Trajectory.Source.SCRIPTED,
        policy_name=kind,
        metadata={"seed": seed, "requested_steps": steps},
    )


def demo_project_build(*, log: Callable[[str], object] = print, **project_fields) -> Project:
    """Create the demo project and its trajectories, reusing whatever already exists.

    project_fields override the demo project's settings when it is created (tests render 64 px clips).
    """
    defaults = {
        "environment": "HalfCheetah-v5",
        "instructions": DEMO_INSTRUCTIONS,
        "criterion": DEMO_CRITERION,
        # HalfCheetah steps at 20 Hz: 20 fps shows every state once, with no repeated frames.
        "fps": 20,
        # Two attempts: the qualification pool holds 20 x 2 items, so a retry never repeats one.
        "qualification_max_attempts": 2,
        **project_fields,
    }
    project, created = Project.objects.get_or_create(name=project_fields.pop("name", DEMO_PROJECT_NAME),
                                                     defaults=defaults)  # fmt: skip
    log(("Created" if created else "Reusing") + f" project {project.name!r}.")
    for kind, seed, steps in DEMO_ROLLOUTS:
        source = Trajectory.Source.RANDOM if kind == "random" else Trajectory.Source.SCRIPTED
        have = project.trajectories.filter(source=source, metadata__seed=seed)
        if kind != "random":
            have = have.filter(policy_name=kind)
        if have.exists():
            continue
        trajectory = _demo_rollout(project=project, kind=kind, seed=seed, steps=steps)
        log(
            f"  rolled out {kind} policy (seed {seed}): {trajectory.length} steps, "
            f"return {trajectory.true_return:.1f}, {trajectory.segments.count()} segments"
        )
    return project


#: Demo gold pairs by pool: (winner kind, loser kind, how many, explanation). Half of them are easy (the better
#: clip also moves more and makes the larger file), half are hard negatives where those cues point the wrong way.
DEMO_GOLD_PLAN: dict[str, tuple[tuple[str, str, int, str], ...]] = {
    GoldPair.Use.QUALIFICATION: (
        ("fast", "flail", 10, "The better clip runs forward with a steady gait; the other flails in place."),
        ("fast", "slow", 10, "Both move forward; the better clip covers much more ground with a steady gait."),
        ("slow", "backwards", 12, "The better clip moves forward, if slowly; the other runs fast, but backwards."),
        ("slow", "flail", 8, "The better clip moves forward steadily; the other thrashes about and goes nowhere."),
    ),
    GoldPair.Use.HONEYPOT: (
        ("fast", "flail", 3, "The better clip runs forward with a steady gait; the other flails in place."),
        ("fast", "slow", 3, "Both move forward; the better clip covers much more ground with a steady gait."),
        ("slow", "backwards", 4, "The better clip moves forward, if slowly; the other runs fast, but backwards."),
        ("slow", "flail", 2, "The better clip moves forward steadily; the other thrashes about and goes nowhere."),
    ),
}
DEMO_GOLD_PAIRS = sum(n for plan in DEMO_GOLD_PLAN.values() for _, _, n, _ in plan)


def _demo_segments_by_kind(project: Project) -> dict[str, list[Segment]]:
    """Ready segments of the demo that clearly show one behaviour (warm-up segments left out by their return)."""
    ready = Segment.objects.filter(project=project, clip__status=Clip.Status.READY).select_related("trajectory")
    kinds: dict[str, list[Segment]] = {"fast": [], "slow": [], "backwards": [], "flail": []}
    # The thresholds are returns of the demo's 1.5 s segments; shorter segments (the integrity tests' 0.5 s
    # clips) are held to the same return per second.
    per_demo_segment = 1.5 / project.segment_seconds
    for seg in ready.order_by("pk"):
        r, name = (seg.true_return or 0.0) * per_demo_segment, seg.trajectory.policy_name
        if seg.trajectory.source == Trajectory.Source.RANDOM and r < -3:
            kinds["flail"].append(seg)
        elif name == "gait" and r > 40:
            kinds["fast"].append(seg)
        elif name == "slow gait" and 0 < r < 15:
            kinds["slow"].append(seg)
        elif name == "backwards gait" and r < -40:
            kinds["backwards"].append(seg)
    return kinds


def demo_gold_build(*, project: Project, rng: np.random.Generator, log: Callable[[str], object] = print) -> int:
    """The demo's gold pools (DEMO_GOLD_PLAN) on distinct clips, hard negatives included; returns pairs made."""
    used = set(gold_clip_uses(project=project))
    kinds = {k: [s for s in segs if s.pk not in used] for k, segs in _demo_segments_by_kind(project).items()}
    for segs in kinds.values():
        rng.shuffle(segs)
    made = 0
    for use, plan in DEMO_GOLD_PLAN.items():
        for winner, loser, n, explanation in plan:
            have = GoldPair.objects.filter(pair__project=project, use=use, explanation=explanation).count()
            for _ in range(n - have):
                if not kinds[winner] or not kinds[loser]:
                    log(f"  not enough {winner} or {loser} clips for another {use} gold pair")
                    break
                win, lose = kinds[winner].pop(), kinds[loser].pop()
                a, b, correct = (win, lose, "a") if rng.integers(2) else (lose, win, "b")
                gold_pair_create(project=project, segment_a=a, segment_b=b, correct=correct,
                                 explanation=explanation, use=use)  # fmt: skip
                made += 1
    return made


DEMO_PRODUCTION_PAIRS = 120


def demo_work_build(*, project: Project, log: Callable[[str], object] = print) -> str:
    """Gold pools, production pairs (honeypots mixed in) and an open sign-up link; returns its token.

    Needs rendered clips: call it after the demo's clips are ready. Reuses what exists.
    """
    rng = np.random.default_rng(2017)
    if GoldPair.objects.filter(pair__project=project).count() < DEMO_GOLD_PAIRS:
        made = demo_gold_build(project=project, rng=rng, log=log)
        pools = GoldPair.objects.filter(pair__project=project)
        log(
            f"Made {made} gold pairs on distinct clips, hard negatives included: "
            f"{pools.filter(use=GoldPair.Use.QUALIFICATION).count()} for the qualification test, "
            f"{pools.filter(use=GoldPair.Use.HONEYPOT).count()} honeypots."
        )
    production = Pair.objects.filter(project=project).exclude(kind=Pair.Kind.GOLD).count()
    if production < DEMO_PRODUCTION_PAIRS:
        made = pairs_sample_with_honeypots(project=project, n=DEMO_PRODUCTION_PAIRS - production, rng=rng)
        log(
            f"Sampled {len(made)} pairs to label ({sum(p.kind == Pair.Kind.OVERLAP for p in made)} in the overlap set, "
            f"{sum(p.kind == Pair.Kind.HONEYPOT for p in made)} honeypots)."
        )
    invitation = Invitation.objects.filter(project=project, max_uses__isnull=True).first()
    if invitation is None:
        invitation = invitation_create(project=project)
    return invitation.token
