"""The PM dashboard's data: context assembly, annotator rows and the charts, from the snapshot and live counts."""

from decimal import Decimal
from urllib.parse import urlencode

from django.urls import reverse

from annotation.media.selectors import clip_counts
from annotation.models import AggregationMethod, Judgement, Membership, Pair, Project
from annotation.quality.figures import parse_time, project_progress
from annotation.quality.flags import FLAG_AGREEMENT, annotator_flags, flagged_counts
from annotation.quality.snapshot import quality_snapshot_for_page
from frontend import charts
from qualification.models import QualificationAttempt
from qualification.selectors import gold_pool_health, honeypot_accuracy_by_annotator, qualification_figures

#: Below this share of labels wrong, Dawid-Skene's estimate beside a low alpha is called optimistic.
DS_OPTIMISTIC = 0.02


def _admin(name: str, **query) -> str:
    url = reverse(f"admin:{name}")
    return f"{url}?{urlencode(query)}" if query else url


def _share(n: float, d: float) -> float | None:
    return n / d if d else None


def dashboard_context(*, project: Project) -> dict:
    """Everything the dashboard page shows about the project, from its quality snapshot and live counts.

    Before the project's first snapshot (being computed on the quality queue; the page never
    computes it) only the header, with the live judgement count, and a note that waits for it.
    """
    snapshot, count_now = quality_snapshot_for_page(project=project)
    if snapshot is None:
        return {"project": project, "snapshot": None, "judgements_now": count_now, "links": _links(project)}
    data = snapshot.data
    alpha = data["alpha"]
    progress = project_progress(project=project)
    clips = clip_counts(project=project)
    honeypots = honeypot_accuracy_by_annotator(project=project)
    flagged = flagged_counts(project=project)
    qual = qualification_figures(project=project)
    price = project.price_per_comparison
    rows = annotator_rows(project=project, data=data, honeypots=honeypots, flagged=flagged)
    below = alpha["value"] is not None and alpha["value"] < project.alpha_target
    # People are paid; synthetic annotators (scripted teachers) are not.
    work = Judgement.objects.filter(pair__project=project, pair__kind__in=list(progress["kinds"]))
    human_votes = work.filter(annotator__synthetic__isnull=True).count()
    return {
        "project": project,
        "snapshot": snapshot,
        "stale_by": count_now - snapshot.judgement_count,
        "progress": progress,
        "progress_kinds": [
            {"kind": Pair.Kind(k).label, **v, "share": _share(v["complete"], v["pairs"])}
            for k, v in progress["kinds"].items()
        ],
        "clips": clips,
        "alpha": alpha,
        "alpha_below": below,
        "alpha_ci_reaches_target": below and alpha["ci"] is not None and alpha["ci"][1] >= project.alpha_target,
        "alpha_low_rows": [r for r in rows if any(f.code in ("alpha", "agreement") for f in r["flags"])][:5],
        "qual": qual,
        "qual_pass_rate": _share(qual["passed"], qual["submitted"]),
        "gold_pools": gold_pools_panel(project=project),
        "cost": {
            "human_votes": human_votes,
            "synthetic_votes": progress["votes"] - human_votes,
            "spent": price * human_votes,
            "outstanding": price * progress["outstanding"],
            "total": price * (human_votes + progress["outstanding"]),
            "currency": project.currency,
        },
        "quality": quality_account(project=project, alpha=alpha, methods=data["methods"]),
        "price_set": price > Decimal(0),
        "methods": data["methods"],
        "method_choices": AggregationMethod.choices,
        "choices": data["choices"],
        "rows": rows,
        "rows_flagged": sum(1 for r in rows if r["flags"]),
        "flagged_total": sum(flagged.values()),
        "charts": dashboard_charts(project=project, data=data, rows=rows),
        "links": _links(project),
    }


def _links(project: Project) -> dict:
    """The admin lists and pages the dashboard links to."""
    return {
        "overlap_pairs": _admin("annotation_pair_changelist", project__id__exact=project.pk, kind__exact="overlap"),
        "pairs": _admin("annotation_pair_changelist", project__id__exact=project.pk),
        "judgements": _admin("annotation_judgement_changelist", pair__project__id__exact=project.pk),
        "flagged": _admin("annotation_judgement_changelist", pair__project__id__exact=project.pk, flagged__exact=1),
        "preferences": _admin("annotation_preference_changelist", pair__project__id__exact=project.pk),
        "memberships": _admin("annotation_membership_changelist", project__id__exact=project.pk),
        "attempts": _admin("qualification_qualificationattempt_changelist", project__id__exact=project.pk),
        "honeypots": _admin("qualification_honeypotanswer_changelist", project__id__exact=project.pk),
        "failed_clips": _admin(
            "annotation_clip_changelist", status__exact="failed", segment__project__id__exact=project.pk
        ),
        "project": reverse("project-edit", args=[project.pk]),
        "reward_models": reverse("project-runs", args=[project.pk]),
    }


def gold_pools_panel(*, project: Project) -> list[dict]:
    """The pool health check, one row per gold pool (qualification test, honeypots), linking to its part of the gold page."""
    page = reverse("gold-pool", args=[project.pk])
    return [{"health": health, "link": f"{page}#pool-{health.use}"} for health in gold_pool_health(project=project)]


def quality_account(*, project: Project, alpha: dict, methods: dict) -> dict:
    """One verdict on label quality from alpha and Dawid-Skene together, so the page never shows two that disagree.

    Alpha measures whether annotators agree with one another on the overlap set; Dawid-Skene
    estimates how often the combined label of a pair is wrong. They answer different questions:
    several noisy votes can still give a reliable majority, and Dawid-Skene's estimate is
    optimistic when annotators share a bias or when few pairs have several answers.
    """
    error = (methods or {}).get("label_error") or {}
    ds = error.get("error") if error.get("suggested_noise") is not None else None
    value = alpha["value"]
    if value is None:
        state = "unknown"
    elif value >= project.alpha_target:
        state = "ok"
    elif ds is not None and ds < DS_OPTIMISTIC:
        state = "disagree_ds_optimistic"  # low alpha beside "almost no labels wrong": trust alpha, say why
    else:
        state = "below"
    return {
        "state": state,
        "ds_error": ds,
        "ds_pairs": error.get("pairs"),
        "suggested_noise": error.get("suggested_noise"),
    }


def _standing(m: Membership, attempts: dict[int, tuple[int, bool]]) -> tuple[str, str]:
    """What a member's badge says (code, label): a member who has not passed the test is not "Active"."""
    if m.status != Membership.Status.ACTIVE or m.qualified_at is not None:
        return m.status, m.get_status_display()
    submitted, _ = attempts.get(m.user_id, (0, False))
    if submitted:
        return "failed_test", "Failed the test"
    return "not_tested", "Not qualified yet"


def annotator_rows(*, project: Project, data: dict, honeypots: dict, flagged: dict) -> list[dict]:
    """One row per member: figures, shares, flags and admin links; flagged and active members first."""
    figures_of = data["annotators"]
    project_alpha = data["alpha"]["value"]
    rows = []
    members = Membership.objects.filter(project=project, role=Membership.Role.ANNOTATOR).select_related(
        "user", "user__synthetic"
    )
    attempts: dict[int, tuple[int, bool]] = {}
    for user_id, passed in QualificationAttempt.objects.filter(project=project, submitted_at__isnull=False).values_list(
        "annotator_id", "passed"
    ):
        n, any_passed = attempts.get(user_id, (0, False))
        attempts[user_id] = (n + 1, any_passed or bool(passed))
    for m in members.order_by("user__username"):
        f = figures_of.get(str(m.user_id), {})
        n = f.get("judgements", 0)
        hp_n, hp_right = honeypots.get(m.user_id, (0, 0))
        sided = f.get("a", 0) + f.get("b", 0)
        flags = annotator_flags(
            figures=f, project_alpha=project_alpha, honeypot_answered=hp_n, honeypot_correct=hp_right,
            project=project, flagged=flagged.get(m.user_id, 0),
        )  # fmt: skip
        standing, standing_label = _standing(m, attempts)
        rows.append(
            {
                "membership": m,
                "standing": standing,
                "standing_label": standing_label,
                "attempts_used": attempts.get(m.user_id, (0, False))[0],
                "user_id": m.user_id,
                "username": m.user.username,
                "synthetic": getattr(m.user, "synthetic", None),  # a reward_models.SyntheticAnnotator, or None
                "judgements": n,
                "per_hour": _share(n, f.get("active_s", 0) / 3600),
                "median_s": None if f.get("median_ms") is None else f["median_ms"] / 1000,
                "too_fast": _share(f.get("too_fast", 0), f.get("timed", 0)),
                "left": _share(f.get("left", 0), sided),
                "equal": _share(f.get("equal", 0), n),
                "cant_tell": _share(f.get("cant_tell", 0), n),
                "honeypot_n": hp_n,
                "honeypot_right": hp_right,
                "honeypot": _share(hp_right, hp_n),
                "agreement": _share(f.get("agreed", 0), f.get("compared", 0)),
                "agreement_n": f.get("compared", 0),
                "agreed_n": f.get("agreed", 0),
                "overlap_agreement": _share(f.get("overlap_agreed", 0), f.get("overlap_compared", 0)),
                "overlap_agreed": f.get("overlap_agreed", 0),
                "overlap_compared": f.get("overlap_compared", 0),
                "alpha_without": f.get("alpha_without"),
                "alpha_gain": None
                if f.get("alpha_without") is None or project_alpha is None
                else f["alpha_without"] - project_alpha,
                "ds_accuracy": f.get("ds_accuracy"),
                "flagged": flagged.get(m.user_id, 0),
                "flags": flags,
                "last_at": parse_time(f.get("last_at")),
                "page": reverse("annotator", args=[project.pk, m.user_id]),
                "admin_judgements": _admin(
                    "annotation_judgement_changelist",
                    pair__project__id__exact=project.pk,
                    annotator__id__exact=m.user_id,
                ),
                "admin_flagged": _admin(
                    "annotation_judgement_changelist",
                    pair__project__id__exact=project.pk,
                    annotator__id__exact=m.user_id,
                    flagged__exact=1,
                ),
                "admin_membership": reverse("admin:annotation_membership_change", args=[m.pk]),
            }
        )
    rows.sort(key=lambda r: (not r["flags"], r["membership"].status != Membership.Status.ACTIVE, -r["judgements"]))
    return rows


def dashboard_charts(*, project: Project, data: dict, rows: list[dict]) -> dict:
    """The dashboard's SVG charts by name: alpha per block and per day, throughput, answers, sides, annotators."""
    alpha = data["alpha"]
    out = {}
    ci = alpha["ci"]
    band = (ci[0], ci[1]) if ci else None
    band_label = f"95% interval of the project's alpha: {ci[0]:.2f}–{ci[1]:.2f}" if ci else ""
    target_label = f"target {project.alpha_target:.2f}"
    for key, points, x_name in (("alpha_block", alpha["by_block"], "block"), ("alpha_day", alpha["by_day"], "day")):
        if not points:
            continue
        values = [p["alpha"] for p in points] + [p["cumulative"] for p in points] + [project.alpha_target]
        low = min([v for v in values if v is not None] + [0.0])
        titles = [
            f"{p['label']}: alpha {'—' if p['alpha'] is None else format(p['alpha'], '.3f')} on {p['units']} overlap pairs "
            f"(cumulative {'—' if p['cumulative'] is None else format(p['cumulative'], '.3f')})"
            for p in points
        ]
        labels = [p["label"][5:] if x_name == "day" else f"{p['end']:,}" for p in points]
        out[key] = charts.line_chart(
            series=[
                charts.Series(
                    "in the window",
                    [p["alpha"] for p in points],
                    color=charts.ACCENT,
                    points=True,
                    width=1.2,
                    titles=titles,
                ),
                charts.Series("cumulative", [p["cumulative"] for p in points], color=charts.INK, width=2.2),
            ],
            x_labels=labels,
            label=f"Krippendorff's alpha per {x_name} with the target line at {project.alpha_target:.2f}",
            y_min=max(-1.0, (int(low * 10) - (1 if low < 0 else 0)) / 10),
            y_max=1.0,
            target=project.alpha_target,
            target_label=target_label,
            band=band,
            band_label=band_label,
            y_format="{:.1f}",
            x_title="overlap answers so far" if x_name == "block" else "day (UTC)",
        )
    points = data["throughput"]["points"]
    if points:
        hourly = data["throughput"]["bucket"] == "hour"
        labels = [p["t"][11:16] if hourly else p["t"][5:10] for p in points]
        out["throughput"] = charts.bar_chart(
            values=[p["n"] for p in points],
            x_labels=labels,
            titles=[f"{p['t'][:16].replace('T', ' ')}: {p['n']:,} judgements" for p in points],
            label=f"Judgements per {'hour' if hourly else 'day'}",
        )
    c = data["choices"]
    if sum(c[k] for k in ("a", "b", "equal", "cant_tell")):
        out["choices"] = charts.hbar_chart(
            rows=[
                ("A better", c["a"], charts.PALETTE["a"]),
                ("B better", c["b"], charts.PALETTE["b"]),
                ("About equal", c["equal"], charts.PALETTE["equal"]),
                ("Can't tell", c["cant_tell"], charts.PALETTE["cant_tell"]),
            ],
            label="Distribution of answers",
        )
        out["sides"] = charts.hbar_chart(
            rows=[("Left screen", c["left"], "#5b8def"), ("Right screen", c["right"], "#9b7bff")],
            label="Left or right screen picked (A/B answers)",
        )
    dots = [
        charts.Point(
            x=r["agreement"],
            y=r["ds_accuracy"],
            size=r["judgements"],
            title=f"{r['username']}: agrees {r['agreement']:.0%}, Dawid-Skene accuracy {r['ds_accuracy']:.0%}, {r['judgements']:,} judgements"
            + (f" — {', '.join(f.label for f in r['flags'])}" if r["flags"] else ""),
            color=charts.ERR if r["flags"] else charts.ACCENT,
            text=r["username"] if r["flags"] else "",
        )
        for r in rows
        if r["agreement"] is not None and r["ds_accuracy"] is not None
    ]
    if dots:
        out["annotators"] = charts.scatter_chart(
            points=dots,
            label="Annotators: agreement with the majority against Dawid-Skene's estimate of their accuracy",
            x_label="agrees with the others' majority",
            y_label="estimated accuracy",
            x_ref=FLAG_AGREEMENT,
        )
    return out
