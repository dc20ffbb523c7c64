"""The demo project: HalfCheetah trajectories from a random and a gait policy, gold pairs, pairs to label, a sign-up link."""

from collections.abc import Callable

import numpy as np

from annotation.access.invitations import invitation_create
from annotation.media.trajectories import trajectory_rollout
from annotation.models import Clip, Invitation, Pair, Project, Segment, Trajectory
from qualification.honeypots import pairs_sample_with_honeypots
from qualification.models import GoldPair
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
#: (policy, seed) of each demo trajectory; 300 steps of HalfCheetah are 15 s, ten 1.5 s segments.
DEMO_ROLLOUTS: tuple[tuple[str, int], ...] = tuple(
    [("random", seed) for seed in range(3)] + [("gait", seed) for seed in range(3)]
)
DEMO_STEPS = 300


def demo_project_build(*, log: Callable[[str], object] = print) -> Project:
    """Create the demo project and its trajectories, reusing whatever already exists."""
    project, created = Project.objects.get_or_create(
        name=DEMO_PROJECT_NAME,
        # HalfCheetah steps at 20 Hz: 20 fps shows every state once, with no repeated frames.
        defaults={
            "environment": "HalfCheetah-v5",
            "instructions": DEMO_INSTRUCTIONS,
            "criterion": DEMO_CRITERION,
            "fps": 20,
        },
    )
    log(("Created" if created else "Reusing") + f" project {project.name!r}.")
    for policy, seed in DEMO_ROLLOUTS:
        source = Trajectory.Source.RANDOM if policy == "random" else Trajectory.Source.SCRIPTED
        if project.trajectories.filter(source=source, metadata__seed=seed).exists():
            continue
        trajectory = trajectory_rollout(project=project, policy=policy, steps=DEMO_STEPS, seed=seed)
        log(
            f"  rolled out {policy} policy (seed {seed}): {trajectory.length} steps, "
            f"return {trajectory.true_return:.1f}, {trajectory.segments.count()} segments"
        )
    return project


DEMO_GOLD_PAIRS = 24
DEMO_PRODUCTION_PAIRS = 120


def demo_work_build(*, project: Project, log: Callable[[str], object] = print) -> str:
    """Gold pairs (gait against random), production pairs and an open sign-up link; returns its token.

    Needs rendered clips: call it after the demo's clips are ready. Reuses what exists.
    """
    rng = np.random.default_rng(2017)
    have = GoldPair.objects.filter(pair__project=project).count()
    if have < DEMO_GOLD_PAIRS:
        ready = Segment.objects.filter(project=project, clip__status=Clip.Status.READY)
        gait = list(ready.filter(trajectory__source=Trajectory.Source.SCRIPTED).order_by("-true_return"))
        rand = list(ready.filter(trajectory__source=Trajectory.Source.RANDOM).order_by("true_return"))
        used = set(Pair.objects.filter(project=project, kind=Pair.Kind.GOLD).values_list("segment_a", "segment_b"))
        made = 0
        for i, g in enumerate(gait):
            for r in rand[i % 3 :: 3]:
                if have + made >= DEMO_GOLD_PAIRS:
                    break
                if (g.true_return or 0) - (r.true_return or 0) < 5 or (g.pk, r.pk) in used or (r.pk, g.pk) in used:
                    continue
                a, b, correct = (g, r, "a") if rng.integers(2) else (r, g, "b")
                gold_pair_create(
                    project=project,
                    segment_a=a,
                    segment_b=b,
                    correct=correct,
                    explanation="The cheetah with the steady gait runs forward; the other flails in place.",
                )
                used.add((a.pk, b.pk))
                made += 1
                break
        log(f"Made {made} gold pairs (gait against random) for the qualification test.")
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
