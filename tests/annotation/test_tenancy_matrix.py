"""Role x endpoint x project: every URL pattern of the site, asked by every role, for its own and another project.

The table below is built against the URL configuration (django.urls.get_resolver): a URL pattern
without an entry fails test_every_url_pattern_has_an_entry, so an endpoint cannot be added without
saying who may call it. Each entry names a profile (who gets what) and how to build the URL for a
project's objects. The matrix test then asks every persona, through Django's test client with real
rows, for the objects of the project they are on ("own") and of the other one ("other"):

- another project's object answers 404, exactly like an id that does not exist (the admin: its
  "doesn't exist" redirect to the admin index), never 403, so ids reveal nothing;
- 403 means the role may never open this kind of page, whatever the project (an annotator on a PM page);
- visitors are sent to a sign-in page (pages, admin) or get 401 (ML API) / 403 (session-only APIs).

Personas: anonymous, an annotator of A, an annotator of B, an annotator removed from A, the PM of A, the
PM of B, the ML engineer of A, the ML engineer of B, a token limited to A (its owner is an ML engineer
of A and B), a superuser. The token persona sends only `Authorization: Token ...`, so pages see a visitor.
"""

import tempfile
import uuid
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pytest
from auditlog.models import LogEntry
from axes.models import AccessAttempt, AccessFailureLog, AccessLog
from django.contrib import admin
from django.contrib.auth.models import Group
from django.contrib.contenttypes.models import ContentType
from django.db import transaction
from django.test import Client
from django.urls import URLResolver, get_resolver
from django.utils import timezone

from annotation.access.roles import ANNOTATOR, ML_ENGINEER, PROJECT_MANAGER
from annotation.access.tokens import token_create
from annotation.datasets.exports import export_build, export_create
from annotation.datasets.filters import DatasetFilters
from annotation.labeling.leasing import pair_next_for
from annotation.labeling.pairs import pair_create
from annotation.labeling.voiding import judgement_void
from annotation.media.presentations import LEASE, presentation_urls
from annotation.models import Assignment, Choice, Invitation, Membership, Project
from qualification.models import (
    GoldPair,
    GoldPoolSettings,
    Honeypot,
    HoneypotAnswer,
    QualificationAttempt,
    QualificationItem,
)
from qualification.services import gold_pair_create
from reward_models.models import RewardModelRun, SyntheticAnnotator
from reward_models.services.bundles import bundle_store

from factories import make_judged_pairs, make_project, make_ready_segments, make_user

# --- Outcomes ---------------------------------------------------------------------------------------------------

OK = "ok"  # reached the view: 2xx, a redirect inside the site, or a 400/405/409 about the request itself
MISSING = "404"  # not found: the same answer as for an id that does not exist
DENIED = "403"  # the role may not open this kind of page on any project
LOGIN = "login"  # sent to the sign-in page
UNAUTH = "401"  # the ML API asks for a token
ADMIN_LOGIN = "admin-login"  # the admin's sign-in page

PERSONAS = ("anonymous", "annotator", "annotator_b", "removed", "pm", "pm_b", "ml", "ml_b", "token_a", "superuser")
#: The project each persona is on ("own"); the other one is "other". Anonymous asks for A's objects.
HOME = {p: ("B" if p.endswith("_b") else "A") for p in PERSONAS}
OTHER = {"A": "B", "B": "A"}
ANNOTATORS = ("annotator", "annotator_b", "removed")
PMS = ("pm", "pm_b")
MLS = ("ml", "ml_b")


def pm_page(persona: str, own: bool) -> str:
    """A PM page of one project (pm_required, then the project must be one the PM manages)."""
    if persona in ("anonymous", "token_a"):
        return LOGIN
    if persona == "superuser":
        return OK
    if persona in PMS:
        return OK if own else MISSING
    return DENIED


def ml_page(persona: str, own: bool) -> str:
    """A page of PMs and ML engineers of the project (the Loop page, a clip's files)."""
    if persona in ("anonymous", "token_a"):
        return LOGIN
    if persona == "superuser":
        return OK
    if persona in PMS + MLS:
        return OK if own else MISSING
    return DENIED


def pm_global(persona: str, own: bool) -> str:
    """A PM page of no project (a new project, the Markdown preview)."""
    return pm_page(persona, True)


def annotator_page(persona: str, own: bool) -> str:
    """An annotator's page of a project: only an admitted (not removed) annotator of it; anyone else 404."""
    if persona in ("anonymous", "token_a"):
        return LOGIN
    return OK if persona in ("annotator", "annotator_b") and own else MISSING


def label_page(persona: str, own: bool) -> str:
    """The label page: like annotator_page, but a removed annotator is told so (403) on their project."""
    return DENIED if persona == "removed" and own else annotator_page(persona, own)


def annotator_api(persona: str, own: bool) -> str:
    """Annotation API (session only): visitors 403 as DRF says for sessions; not on the project 404; removed 403."""
    if persona in ("anonymous", "token_a"):
        return DENIED
    if persona == "removed" and own:
        return DENIED
    return OK if persona in ("annotator", "annotator_b") and own else MISSING


def holder_only(persona: str, own: bool) -> str:
    """A lease's or attempt's own URLs: only the annotator holding it; everyone else, signed in or not, 404."""
    if persona in ("anonymous", "token_a"):
        return DENIED  # no session: the session API refuses before looking (DRF's 403 for session APIs)
    return OK if persona in ("annotator", "annotator_b") and own else MISSING


def holder_page(persona: str, own: bool) -> str:
    """An attempt's pages: visitors sign in first; then only the annotator who took it."""
    if persona in ("anonymous", "token_a"):
        return LOGIN
    return OK if persona in ("annotator", "annotator_b") and own else MISSING


def media_link(persona: str, own: bool) -> str:
    """A presentation's signed media URL: only for the annotator it was made for; 404 for anyone else."""
    return OK if persona in ("annotator", "annotator_b") and own else MISSING


def ml_api(persona: str, own: bool) -> str:
    """The ML API on one project's rows: PMs and ML engineers of it, a token limited to it, superusers."""
    if persona == "anonymous":
        return UNAUTH
    if persona in ANNOTATORS:
        return DENIED
    if persona == "superuser":
        return OK
    return OK if own else MISSING


def ml_api_global(persona: str, own: bool) -> str:
    """The ML API's project list: every caller of the ML API gets a list (filtered: see its own test)."""
    return ml_api(persona, True)


def schema(persona: str, own: bool) -> str:
    """The OpenAPI schema: staff, PMs and ML engineers, by session or token."""
    return UNAUTH if persona == "anonymous" else DENIED if persona in ANNOTATORS else OK


def docs_page(persona: str, own: bool) -> str:
    """Swagger UI and Redoc: signed-in staff, PMs and ML engineers."""
    if persona in ("anonymous", "token_a"):
        return LOGIN
    return DENIED if persona in ANNOTATORS else OK


def tokens_page(persona: str, own: bool) -> str:
    """The API tokens page: PMs and ML engineers (and superusers)."""
    if persona in ("anonymous", "token_a"):
        return LOGIN
    return DENIED if persona in ANNOTATORS else OK


def token_revoke_page(persona: str, own: bool) -> str:
    """Revoking a token: only its owner (the token persona's owner signs in by session, which this client does not)."""
    if persona in ("anonymous", "token_a"):
        return LOGIN
    return DENIED if persona in ANNOTATORS else MISSING


def signed_in(persona: str, own: bool) -> str:
    """Any signed-in user (home: its content is checked in its own test)."""
    return LOGIN if persona in ("anonymous", "token_a") else OK


def public(persona: str, own: bool) -> str:
    """Open to everyone (sign-in pages, an invitation link: the link itself is the capability)."""
    return OK


def admin_object(persona: str, own: bool) -> str:
    """An admin page of one project's row: staff PMs of that project and superusers; another project's row is missing."""
    if persona == "superuser":
        return OK
    if persona in PMS:
        return OK if own else MISSING
    return ADMIN_LOGIN  # visitors, annotators, ML engineers and tokens are not staff


def admin_global(persona: str, own: bool) -> str:
    """An admin page of no one row (index, lists, add forms): staff (PMs) and superusers."""
    return OK if persona in PMS + ("superuser",) else ADMIN_LOGIN


def admin_autocomplete(persona: str, own: bool) -> str:
    """The admin's autocomplete endpoint: staff only; without a field to complete it refuses (403)."""
    return DENIED if persona in PMS + ("superuser",) else ADMIN_LOGIN


def admin_no_add(persona: str, own: bool) -> str:
    """An add page of rows only the system writes (judgements, exports, honeypot answers, login records): refused to all."""
    return DENIED if persona in PMS + ("superuser",) else ADMIN_LOGIN


def admin_nothing_there(persona: str, own: bool) -> str:
    """No page there: "view on site" of a project (projects have no public page) or an unknown admin path."""
    return MISSING if persona in PMS + ("superuser",) else ADMIN_LOGIN


def lease_holder(persona: str, own: bool) -> str:
    """Answering or releasing a lease: only its holder; anyone else is told the pair is not leased to them (403),
    the same answer as for a made-up lease token, so a token reveals nothing."""
    return OK if persona in ("annotator", "annotator_b") and own else DENIED


def item_holder(persona: str, own: bool) -> str:
    """Answering a test item: only the annotator taking the test; anyone else (and a made-up item) 403 not_yours."""
    return OK if persona in ("annotator", "annotator_b") and own else DENIED


def lease_release(persona: str, own: bool) -> str:
    """Leaving pairs: any signed-in user may send lease ids; only their own leases are released (a count comes back)."""
    return DENIED if persona in ("anonymous", "token_a") else OK


def admin_superuser_only(persona: str, own: bool) -> str:
    """Users, groups and login records: only superusers manage them (no role holds an auth permission)."""
    if persona == "superuser":
        return OK
    return DENIED if persona in PMS else ADMIN_LOGIN


@dataclass(frozen=True)
class Entry:
    """How to ask for a URL pattern for one project's rows, and who should get what."""

    expect: Callable[[str, bool], str]
    kwargs: Callable[["World", str, str], dict] = lambda w, p, persona: {}
    method: str = "get"
    data: Callable[["World", str], dict] | None = None


def _pk(w, p, persona):
    return {"pk": w.project[p].pk}


def _project_id(w, p, persona):
    return {"project_id": w.project[p].pk}


#: Every non-admin URL pattern by name.
TABLE: dict[str, Entry] = {
    # Site
    "home": Entry(signed_in),
    "login": Entry(public),
    "logout": Entry(public),  # GET is 405 (logging out is a POST); nothing of a project there
    "join": Entry(public, lambda w, p, persona: {"token": w.invitation[p].token}),
    # PM pages
    "project-new": Entry(pm_global),
    "markdown-preview": Entry(pm_global, method="post"),
    "project-detail": Entry(pm_page, _pk),
    "project-progress": Entry(pm_page, _pk),
    "project-edit": Entry(pm_page, _pk),
    "project-status": Entry(pm_page, _pk, method="post"),
    "invitations": Entry(pm_page, _pk),
    "invitations-email": Entry(pm_page, _pk, method="post"),
    "invitation-revoke": Entry(
        pm_page, lambda w, p, persona: {"pk": w.project[p].pk, "invitation_id": w.invitation[p].pk}, method="post"
    ),
    "annotator": Entry(pm_page, lambda w, p, persona: {"pk": w.project[p].pk, "user_id": w.annotator[p].pk}),
    "annotator-status": Entry(
        pm_page, lambda w, p, persona: {"pk": w.project[p].pk, "user_id": w.annotator[p].pk}, method="post"
    ),
    "upload": Entry(pm_page, _pk),
    "exports": Entry(pm_page, _pk),
    "exports-status": Entry(pm_page, _pk),
    "export-download": Entry(pm_page, lambda w, p, persona: {"pk": w.project[p].pk, "export_id": w.export[p].pk}),
    "dashboard": Entry(pm_page, _pk),
    "dashboard-settings": Entry(pm_page, _pk, method="post"),
    "dashboard-refresh": Entry(pm_page, _pk, method="post"),
    "dashboard-snapshot": Entry(pm_page, _pk),
    "dashboard-membership": Entry(
        pm_page,
        lambda w, p, persona: {"pk": w.project[p].pk, "membership_id": w.membership[p].pk},
        method="post",
        data=lambda w, p: {"action": "pause"},
    ),
    "project-runs": Entry(pm_page, _pk),
    "project-history": Entry(pm_page, _pk),
    "gold-pool": Entry(pm_page, _pk),
    "gold-settings": Entry(pm_page, _pk, method="post", data=lambda w, p: {"gold_clip_reuse": "1"}),
    "gold-retire": Entry(
        pm_page, lambda w, p, persona: {"pk": w.project[p].pk, "gold_id": w.spare_gold[p].pk}, method="post"
    ),
    "project-runs-status": Entry(pm_page, _pk),
    "project-synthetic-start": Entry(pm_page, _pk, method="post"),
    "run-detail": Entry(pm_page, lambda w, p, persona: {"pk": w.run[p].pk}),
    "run-cancel": Entry(pm_page, lambda w, p, persona: {"pk": w.run[p].pk}, method="post"),
    "run-bundle": Entry(pm_page, lambda w, p, persona: {"pk": w.run[p].pk}),
    # PMs and ML engineers
    "project-loop": Entry(ml_page, _pk),
    "pm-clip-media": Entry(
        ml_page, lambda w, p, persona: {"pk": w.project[p].pk, "clip_id": w.clip[p].pk, "file": "poster"}
    ),
    # Annotators
    "work": Entry(annotator_page, _pk),
    "label": Entry(label_page, _pk),
    "label-progress": Entry(annotator_page, _pk),
    "qualification-start": Entry(annotator_page, _pk),
    "qualification-take": Entry(
        holder_page, lambda w, p, persona: {"pk": w.project[p].pk, "attempt_id": w.attempt[p].pk}
    ),
    "qualification-submit": Entry(
        holder_page, lambda w, p, persona: {"pk": w.project[p].pk, "attempt_id": w.attempt[p].pk}, method="post"
    ),
    "qualification-result": Entry(
        holder_page, lambda w, p, persona: {"pk": w.project[p].pk, "attempt_id": w.attempt[p].pk}
    ),
    "presented-media": Entry(media_link, lambda w, p, persona: {"token": w.media_token[p]}),
    "api-pair-next": Entry(annotator_api, _project_id, method="post"),
    "api-judgement-submit": Entry(
        lease_holder,
        method="post",
        data=lambda w, p: {"assignment": str(w.lease[p].token), "choice": "left", "client_id": str(uuid.uuid4())},
    ),
    "api-lease-release": Entry(
        lease_release, method="post", data=lambda w, p: {"assignments": [str(w.lease[p].token)]}
    ),
    "api-qualification-next": Entry(
        holder_only, lambda w, p, persona: {"attempt_id": w.open_attempt[p].pk}, method="post"
    ),
    "api-qualification-answer": Entry(
        item_holder,
        lambda w, p, persona: {"token": w.item[p].token},
        method="post",
        data=lambda w, p: {"choice": "left"},
    ),
    # Tokens
    "api-tokens": Entry(tokens_page),
    "api-token-revoke": Entry(token_revoke_page, lambda w, p, persona: {"pk": w.token.pk}, method="post"),
    # API schema and reference
    "api-schema": Entry(schema),
    "api-docs": Entry(docs_page),
    "api-redoc": Entry(docs_page),
    # ML API
    "api-project-list": Entry(ml_api_global),
    "api-project-detail": Entry(ml_api, _project_id),
    "api-project-quotas": Entry(ml_api, _project_id),
    "api-trajectory-upload": Entry(ml_api, _project_id, method="post"),
    "api-trajectory-detail": Entry(ml_api, lambda w, p, persona: {"trajectory_id": w.trajectory[p].pk}),
    "api-segment-list": Entry(ml_api, _project_id),
    "api-segment-detail": Entry(ml_api, lambda w, p, persona: {"segment_id": w.segment[p].pk}),
    "api-clip-detail": Entry(ml_api, lambda w, p, persona: {"clip_id": w.clip[p].pk}),
    "api-clip-file": Entry(ml_api, lambda w, p, persona: {"clip_id": w.clip[p].pk, "file": "poster"}),
    "api-pair-list": Entry(ml_api, _project_id),
    "api-query-next": Entry(ml_api, _project_id),
    "api-judgement-list": Entry(ml_api, _project_id),
    "api-preference-list": Entry(ml_api, _project_id),
    "api-export-list": Entry(ml_api, _project_id),
    "api-export-start": Entry(ml_api, _project_id, method="post"),
    "api-export-detail": Entry(ml_api, lambda w, p, persona: {"export_id": w.export[p].pk}),
    "api-export-download": Entry(ml_api, lambda w, p, persona: {"export_id": w.export[p].pk}),
    "api-run-list": Entry(ml_api, _project_id),
    "api-run-start": Entry(ml_api, _project_id, method="post"),
    "api-run-detail": Entry(ml_api, lambda w, p, persona: {"run_id": w.run[p].pk}),
    "api-run-cancel": Entry(ml_api, lambda w, p, persona: {"run_id": w.run[p].pk}, method="post"),
    "api-run-bundle": Entry(ml_api, lambda w, p, persona: {"run_id": w.run[p].pk}),
}

#: Admin pages that are not one model's: by route under admin/.
ADMIN_SITE: dict[str, Entry] = {
    "": Entry(admin_global),
    "login/": Entry(public),
    "logout/": Entry(public),
    "password_change/": Entry(admin_global),
    "password_change/done/": Entry(admin_global),
    "autocomplete/": Entry(admin_autocomplete),
    "jsi18n/": Entry(admin_global),
    "auth/user/<id>/password/": Entry(admin_superuser_only, lambda w, p, persona: {"id": w.annotator[p].pk}),
    "r/<path:content_type_id>/<path:object_id>/": Entry(
        admin_nothing_there,
        lambda w, p, persona: {"content_type_id": w.project_content_type, "object_id": w.project[p].pk},
    ),
    "^(?P<app_label>auth|axes|auditlog|annotation|qualification|reward_models)/$": Entry(
        admin_global, lambda w, p, persona: {"app_label": "annotation"}
    ),
    "(?P<url>.*)$": Entry(admin_nothing_there, lambda w, p, persona: {"url": "no-such-page/"}),
}

#: Each registered admin model: the row of a project it is checked with (None: not a project's row).
ADMIN_ROWS: dict[str, Callable[["World", str], object] | None] = {
    "annotation.project": lambda w, p: w.project[p],
    "annotation.trajectory": lambda w, p: w.trajectory[p],
    "annotation.segment": lambda w, p: w.segment[p],
    "annotation.clip": lambda w, p: w.clip[p],
    "annotation.membership": lambda w, p: w.membership[p],
    "annotation.invitation": lambda w, p: w.invitation[p],
    "annotation.pair": lambda w, p: w.pair[p],
    "annotation.judgement": lambda w, p: w.judgement[p],
    "annotation.judgementvoid": lambda w, p: w.void[p],
    "annotation.preference": lambda w, p: w.pair[p].preference,
    "annotation.assignment": lambda w, p: w.lease_assignment[p],
    "annotation.datasetexport": lambda w, p: w.export[p],
    # A person's, not a project's: a PM sees the tokens of people on their projects (the token's owner is on A and B).
    "annotation.apitoken": lambda w, p: w.token,
    "qualification.goldpair": lambda w, p: w.gold[p],
    "qualification.goldpoolsettings": lambda w, p: w.pool_settings[p],
    "qualification.qualificationattempt": lambda w, p: w.attempt[p],
    "qualification.honeypot": lambda w, p: w.honeypot[p],
    "qualification.honeypotanswer": lambda w, p: w.honeypot_answer[p],
    "reward_models.rewardmodelrun": lambda w, p: w.run[p],
    "reward_models.syntheticannotator": lambda w, p: w.synthetic[p],
    "auth.user": lambda w, p: w.annotator[p],
    "auth.group": lambda w, p: w.group,
    "axes.accessattempt": lambda w, p: w.axes["accessattempt"],
    "axes.accessfailurelog": lambda w, p: w.axes["accessfailurelog"],
    "axes.accesslog": lambda w, p: w.axes["accesslog"],
    "auditlog.logentry": lambda w, p: w.log_entry[p],
}
#: Models whose rows only the system writes: their add page is refused to everyone.
NO_ADD = ("annotation.judgement", "annotation.datasetexport", "qualification.honeypotanswer",
          "reward_models.syntheticannotator", "axes.accessattempt", "axes.accessfailurelog", "axes.accesslog")  # fmt: skip
SUPERUSER_ONLY_APPS = ("auth", "axes", "auditlog")
#: History, and what is derived from it: nobody adds or deletes these in the admin, superusers included.
READ_ONLY = ("annotation.judgement", "annotation.judgementvoid", "annotation.preference", "auditlog.logentry")


def url_patterns(patterns=None, prefix: str = ""):
    """(route, name) of every URL pattern of the site, routes joined from the root."""
    for p in get_resolver().url_patterns if patterns is None else patterns:
        if isinstance(p, URLResolver):
            yield from url_patterns(p.url_patterns, prefix + str(p.pattern))
        else:
            yield prefix + str(p.pattern), p.name


def _admin_model_routes() -> dict[str, tuple[str, str]]:
    """admin/<app>/<model>/... routes: route -> (model label, page)."""
    out = {}
    for model in admin.site._registry:
        base = f"admin/{model._meta.app_label}/{model._meta.model_name}/"
        for page in ("", "add/", "<path:object_id>/history/", "<path:object_id>/delete/", "<path:object_id>/change/",
                     "<path:object_id>/"):  # fmt: skip
            out[base + page] = (model._meta.label_lower, page)
    return out


def entry_for(route: str, name: str | None) -> Entry | None:
    """The table's entry for a URL pattern, or None when it has none."""
    models = _admin_model_routes()
    if route in models:
        label, page = models[route]
        if label not in ADMIN_ROWS:
            return None
        row = ADMIN_ROWS[label]

        def of_row(w, p, persona):
            return {"object_id": row(w, p).pk}

        def no_args(w, p, persona):
            return {}

        if page == "add/" and label in NO_ADD + READ_ONLY:
            return Entry(admin_no_add)
        if page == "<path:object_id>/delete/" and label in READ_ONLY:
            return Entry(admin_no_add, of_row)
        if page == "<path:object_id>/":
            return Entry(admin_global, of_row)  # redirects to change/ for any id, found or not
        if label.split(".")[0] in SUPERUSER_ONLY_APPS:
            return Entry(admin_superuser_only, of_row if "object_id" in page else no_args)
        if "object_id" not in page or label == "annotation.apitoken":
            return Entry(admin_global, of_row if "object_id" in page else no_args)
        return Entry(admin_object, of_row)
    if route.startswith("admin/"):
        return ADMIN_SITE.get(route.removeprefix("admin/"))
    return TABLE.get(name)


def test_every_url_pattern_has_an_entry():
    missing = [f"{route} (name {name!r})" for route, name in url_patterns() if entry_for(route, name) is None]
    assert not missing, (
        "These URL patterns have no entry in tests/annotation/test_tenancy_matrix.py (TABLE, ADMIN_SITE or "
        "ADMIN_ROWS): say who may call them and how to build them for a project's rows:\n  " + "\n  ".join(missing)
    )
    names = {name for _, name in url_patterns()}
    stale = sorted(set(TABLE) - names)
    assert not stale, f"TABLE names URLs that no longer exist: {stale}"


# --- The world: two projects with everything a URL can point at ------------------------------------------------


class World:
    """Projects A and B, each with trajectories, clips, pairs, votes, a lease, an export, runs, gold, an invitation."""

    def __init__(self):
        self.project, self.trajectory, self.segment, self.clip, self.pair, self.judgement = {}, {}, {}, {}, {}, {}
        self.invitation, self.membership, self.annotator, self.export, self.run, self.lease = {}, {}, {}, {}, {}, {}
        self.lease_assignment, self.media_token, self.attempt, self.open_attempt, self.item = {}, {}, {}, {}, {}
        self.gold, self.pool_settings, self.honeypot, self.honeypot_answer, self.synthetic = {}, {}, {}, {}, {}
        self.spare_gold, self.void, self.log_entry = {}, {}, {}
        self.users, segments_by = {}, {}
        for letter in "AB":
            project = make_project(name=f"Tenancy {'Alpha' if letter == 'A' else 'Bravo'}", open_tenancy=False,
                                   qualification_size=2)  # fmt: skip
            self.project[letter] = project
            segments = segments_by[letter] = make_ready_segments(project, 8, seed=ord(letter))
            self.segment[letter], self.clip[letter] = segments[0], segments[0].clip
            self.trajectory[letter] = segments[0].trajectory
            voters = [make_user(f"voter{letter}{i}", role=ANNOTATOR, open_tenancy=False) for i in range(3)]
            for v in voters:
                Membership.objects.create(project=project, user=v, qualified_at=timezone.now())
            pairs = make_judged_pairs(project, segments[2:], [[(v, Choice.A) for v in voters]] * 2)
            self.pair[letter], self.judgement[letter] = pairs[0], pairs[0].judgements.first()
            self.invitation[letter] = Invitation.objects.create(project=project, token=f"tenancy-{letter}")
            self.gold[letter] = gold_pair_create(project=project, segment_a=segments[0], segment_b=segments[1],
                                                 correct="a", explanation="A runs.", use=GoldPair.Use.QUALIFICATION)  # fmt: skip
            self.pool_settings[letter] = GoldPoolSettings.objects.get_or_create(project=project)[0]
            # A gold pair to retire (the retire URL), and a voided vote (the voids' admin).
            self.spare_gold[letter] = gold_pair_create(project=project, segment_a=segments[5], segment_b=segments[6],
                                                       correct="a", explanation="A runs.", use=GoldPair.Use.HONEYPOT)  # fmt: skip
            self.void[letter] = judgement_void(
                judgement_id=pairs[1].judgements.first().pk,
                author=make_user(f"voider{letter}", open_tenancy=False),
                reason="Matrix test: a vote taken back.",
            )
            self.log_entry[letter] = LogEntry.objects.get_for_object(project).first()
            export = export_create(project=project, user=None, filters=DatasetFilters())
            export_build(export_id=export.pk)
            export.refresh_from_db()
            self.export[letter] = export
            run = RewardModelRun.objects.create(project=project, status=RewardModelRun.Status.SUCCEEDED)
            with tempfile.TemporaryDirectory() as tmp:
                (Path(tmp) / "config.json").write_text("{}")
                RewardModelRun.objects.filter(pk=run.pk).update(**bundle_store(run=run, directory=Path(tmp)))
            self.run[letter] = run
        for letter in "AB":
            project = self.project[letter]
            # The annotator persona of this project: qualified, with a live lease and a taken test.
            annotator = make_user(f"annotator{letter}", role=ANNOTATOR, open_tenancy=False)
            self.annotator[letter] = annotator
            self.membership[letter] = Membership.objects.create(
                project=project, user=annotator, qualified_at=timezone.now()
            )
            fresh = make_ready_segments(project, 2, seed=100 + ord(letter))
            pair_create(project=project, segment_a=fresh[0], segment_b=fresh[1])
            lease = pair_next_for(annotator=annotator, project=project)
            assert lease is not None
            self.lease[letter] = lease
            urls = presentation_urls(kind=LEASE, holder=lease.token, user_id=annotator.pk, expires_at=lease.expires_at)
            self.media_token[letter] = urls["left"]["poster"].rsplit("/", 1)[-1]
            self.attempt[letter] = QualificationAttempt.objects.create(
                project=project, annotator=annotator, number=1, total=1, submitted_at=timezone.now(), correct_count=1,
                accuracy=1.0, passed=True,
            )  # fmt: skip
            self.open_attempt[letter] = QualificationAttempt.objects.create(
                project=project, annotator=annotator, number=2, total=1
            )
            self.item[letter] = QualificationItem.objects.create(
                attempt=self.open_attempt[letter], gold=self.gold[letter], position=0, left_is_a=True,
                served_at=timezone.now(),
            )  # fmt: skip
            segments = segments_by[letter]
            honeypot_gold = gold_pair_create(project=project, segment_a=segments[2], segment_b=segments[3],
                                             correct="a", explanation="A runs.", use=GoldPair.Use.HONEYPOT)  # fmt: skip
            self.honeypot[letter] = Honeypot.objects.create(
                pair=pair_create(project=project, segment_a=fresh[0], segment_b=segments[4], kind="honeypot"),
                gold=honeypot_gold,
            )
            self.honeypot_answer[letter] = HoneypotAnswer.objects.create(
                judgement=self.judgement[letter], honeypot=self.honeypot[letter], project=project,
                annotator=self.judgement[letter].annotator, correct=True, created_at=timezone.now(),
            )  # fmt: skip
            bot = make_user(f"synthetic{letter}", role=ANNOTATOR, open_tenancy=False)
            Membership.objects.create(project=project, user=bot)
            self.synthetic[letter] = SyntheticAnnotator.objects.create(user=bot, teacher="oracle")
        for letter in "AB":
            self.lease_assignment[letter] = Assignment.objects.get(token=self.lease[letter].token)
        # The other personas
        a, b = self.project["A"], self.project["B"]
        self.users["annotator"], self.users["annotator_b"] = self.annotator["A"], self.annotator["B"]
        removed = make_user("removed", role=ANNOTATOR, open_tenancy=False)
        Membership.objects.create(
            project=a, user=removed, status=Membership.Status.REMOVED, qualified_at=timezone.now()
        )
        self.users["removed"] = removed
        for persona, project, role, grp in (("pm", a, Membership.Role.PM, PROJECT_MANAGER),
                                            ("pm_b", b, Membership.Role.PM, PROJECT_MANAGER),
                                            ("ml", a, Membership.Role.ML_ENGINEER, ML_ENGINEER),
                                            ("ml_b", b, Membership.Role.ML_ENGINEER, ML_ENGINEER)):  # fmt: skip
            user = make_user(persona, role=grp, open_tenancy=False, is_staff=grp == PROJECT_MANAGER)
            Membership.objects.create(project=project, user=user, role=role)
            self.users[persona] = user
        owner = make_user("token-owner", role=ML_ENGINEER, open_tenancy=False)
        for project in (a, b):
            Membership.objects.create(project=project, user=owner, role=Membership.Role.ML_ENGINEER)
        self.token, self.secret = token_create(user=owner, name="A only", can_write=True, project_ids=[a.pk])
        self.users["superuser"] = make_user("root", open_tenancy=False, is_staff=True, is_superuser=True)
        common = {"user_agent": "test", "ip_address": "127.0.0.1", "username": "someone", "http_accept": "*/*",
                  "path_info": "/accounts/login/", "attempt_time": timezone.now()}  # fmt: skip
        self.axes = {
            "accessattempt": AccessAttempt.objects.create(**common, get_data="", post_data="", failures_since_start=1),
            "accesslog": AccessLog.objects.create(**common),
            "accessfailurelog": AccessFailureLog.objects.create(**common),
        }
        self.group = Group.objects.get(name=ANNOTATOR)
        self.project_content_type = ContentType.objects.get_for_model(Project).pk


@pytest.fixture
def world(db, settings, tmp_path):
    settings.MEDIA_ROOT = str(tmp_path / "media")
    return World()


def _client(world: World, persona: str) -> Client:
    if persona == "anonymous":
        return Client()
    if persona == "token_a":
        return Client(HTTP_AUTHORIZATION=f"Token {world.secret}")
    client = Client()
    client.force_login(world.users[persona])
    return client


def _outcome(response, route: str) -> str:
    code = response.status_code
    location = response.get("Location", "")
    if code == 404:
        return MISSING
    if code == 401:
        return UNAUTH
    if code == 403:
        return DENIED
    if code in (301, 302) and location.startswith("/accounts/login/"):
        return LOGIN
    if code in (301, 302) and location.startswith("/admin/login/"):
        return ADMIN_LOGIN
    if code in (301, 302) and location == "/admin/" and route.startswith("admin/") and "object_id" in route:
        return MISSING  # the admin's "… doesn't exist. Perhaps it was deleted?"
    if code >= 500:
        return f"server error {code}"
    return OK


def _path(route_name: str | None, route: str, kwargs: dict) -> str:
    """The URL of a pattern with kwargs, by name where it has one, else by filling the route."""
    from django.urls import reverse

    if route_name and not route.startswith("admin/"):
        return reverse(route_name, kwargs=kwargs)
    if "(?P<app_label>" in route:
        return f"/admin/{kwargs['app_label']}/"
    if "(?P<url>" in route:
        return f"/admin/{kwargs['url']}"
    path = "/" + route
    for key, value in kwargs.items():
        for form in (f"<path:{key}>", f"<int:{key}>", f"<str:{key}>", f"<{key}>"):
            path = path.replace(form, str(value))
    return path


def test_every_role_gets_what_the_table_says_for_its_own_and_another_project(world):
    clients = {p: _client(world, p) for p in PERSONAS}
    wrong = []
    asked = 0
    for route, name in url_patterns():
        entry = entry_for(route, name)
        for persona in PERSONAS:
            for own in (True, False):
                if persona == "anonymous" and not own:
                    continue
                letter = HOME[persona] if own else OTHER[HOME[persona]]
                path = _path(name, route, entry.kwargs(world, letter, persona))
                data = entry.data(world, letter) if entry.data else {}
                with transaction.atomic():  # each request's writes are undone: the next one sees the same world
                    client = clients[persona]
                    if entry.method == "post" and route.startswith("api/"):
                        response = client.post(path, data, content_type="application/json")
                    else:
                        response = getattr(client, entry.method)(path, data)
                    transaction.set_rollback(True)
                asked += 1
                got, expected = _outcome(response, route), entry.expect(persona, own)
                if got != expected:
                    where = "own project" if own else "other project"
                    wrong.append(f"{entry.method.upper()} {path} as {persona} ({where}): {got}, expected {expected}")
    assert not wrong, f"{len(wrong)} of {asked} answers differ from the table:\n  " + "\n  ".join(wrong)


# --- Lists show only the caller's projects ------------------------------------------------------------------------


def test_lists_and_choices_show_only_the_callers_projects(world):
    alpha, bravo = world.project["A"].name, world.project["B"].name
    token = _client(world, "token_a")
    names = [p["name"] for p in token.get("/api/v1/projects").json()["results"]]
    assert names == [alpha]  # its owner is on both; the token is limited to A
    ml_b = _client(world, "ml_b")
    assert [p["name"] for p in ml_b.get("/api/v1/projects").json()["results"]] == [bravo]
    root = _client(world, "superuser")
    assert {alpha, bravo} <= {p["name"] for p in root.get("/api/v1/projects").json()["results"]}

    pm = _client(world, "pm")
    home = pm.get("/").content.decode()
    assert alpha in home and bravo not in home
    for label in ADMIN_ROWS:
        if label.split(".")[0] in SUPERUSER_ONLY_APPS:
            continue
        page = pm.get(f"/admin/{label.replace('.', '/')}/")
        assert page.status_code == 200, label
        assert bravo not in page.content.decode(), f"the {label} list shows project B's name to A's PM"
    add = pm.get("/admin/annotation/trajectory/add/").content.decode()
    assert alpha in add and bravo not in add  # the project choices
    both = root.get("/admin/annotation/trajectory/").content.decode()
    assert alpha in both and bravo in both


def test_the_tokens_page_limits_a_token_to_some_of_ones_projects(world):
    owner = world.token.user
    client = Client()
    client.force_login(owner)
    page = client.get("/account/api-tokens/").content.decode()
    assert world.project["A"].name in page and world.project["B"].name in page  # the owner is on both
    assert "all yours" not in page and "A only" in page
    r = client.post(
        "/account/api-tokens/", {"name": "B only", "scopes": ["read"], "projects": [world.project["B"].pk]}, follow=True
    )
    secret = r.context["secret"]
    limited = Client(HTTP_AUTHORIZATION=f"Token {secret}")
    assert [p["id"] for p in limited.get("/api/v1/projects").json()["results"]] == [world.project["B"].pk]
    assert limited.get(f"/api/v1/projects/{world.project['A'].pk}").status_code == 404
    # A project the owner is not on cannot be named: 400 on the page, nothing created.
    stranger = make_project(name="Not theirs", open_tenancy=False)
    r = client.post("/account/api-tokens/", {"name": "sneaky", "scopes": ["read"], "projects": [stranger.pk]})
    assert r.status_code == 400 and "only to projects you are" in r.content.decode()
    assert not owner.api_tokens.filter(name="sneaky").exists()


def test_creating_a_project_makes_its_creator_its_pm_and_nobody_else_sees_it(world):
    from frontend.forms import ProjectForm

    blank = ProjectForm(creating=True)
    values = {name: blank[name].value() for name in blank.fields}  # the form's defaults, as the page shows them
    values = {k: v for k, v in values.items() if v not in (None, False)}
    values.update(name="Fresh tenancy", criterion="runs forward", instructions="Run.", price_per_comparison="0.05")
    pm = _client(world, "pm")
    r = pm.post("/projects/new/", values)
    project = Project.objects.filter(name="Fresh tenancy").first()
    assert project is not None, r.context["form"].errors
    assert Membership.objects.get(project=project, user=world.users["pm"]).role == Membership.Role.PM
    assert pm.get(f"/projects/{project.pk}/dashboard/").status_code == 200
    assert _client(world, "pm_b").get(f"/projects/{project.pk}/dashboard/").status_code == 404
    assert _client(world, "ml").get(f"/api/v1/projects/{project.pk}").status_code == 404


def test_the_upgrade_puts_existing_pms_and_ml_engineers_on_existing_projects(db):
    """Migration 0015 (old deployments keep working): every PM (or staff) and ML engineer joins every project."""
    import importlib

    from django.apps import apps

    upgrade = importlib.import_module("annotation.migrations.0015_existing_staff_join_existing_projects")
    old = [make_project(open_tenancy=False) for _ in range(2)]
    pm = make_user("old-pm", role=PROJECT_MANAGER, open_tenancy=False)
    staff = make_user("old-staff", is_staff=True, open_tenancy=False)
    ml = make_user("old-ml", role=ML_ENGINEER, open_tenancy=False)
    annotator = make_user("old-annotator", role=ANNOTATOR, open_tenancy=False)
    both = make_user("pm-and-ml", role=PROJECT_MANAGER, open_tenancy=False)
    both.groups.add(Group.objects.get(name=ML_ENGINEER))
    Membership.objects.create(project=old[0], user=ml, qualified_at=timezone.now())  # an ML engineer who also labels
    upgrade.staff_join_projects(apps, None)
    roles = {(m.project_id, m.user.username): m.role for m in Membership.objects.select_related("user")}
    for project in old:
        assert roles[(project.pk, "old-pm")] == roles[(project.pk, "old-staff")] == Membership.Role.PM
        assert roles[(project.pk, "pm-and-ml")] == Membership.Role.PM
        assert (project.pk, "old-annotator") not in roles
    assert roles[(old[0].pk, "old-ml")] == Membership.Role.ANNOTATOR  # kept as it was
    assert roles[(old[1].pk, "old-ml")] == Membership.Role.ML_ENGINEER
    upgrade.staff_join_projects(apps, None)  # running it again adds nothing
    assert Membership.objects.count() == len(roles)
    assert pm and staff and annotator
