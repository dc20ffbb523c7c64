"""Django admin for annotation: projects, trajectories (with .npz upload), segments and clips; users.

Judgements, their voids and preferences are read-only here for everyone, superusers included.
"""

from django import forms
from django.contrib import admin, messages
from django.contrib.auth.admin import UserAdmin
from django.contrib.auth.forms import AdminUserCreationForm, UserChangeForm
from django.contrib.auth.models import User
from django.db.models import Count, Q
from django.shortcuts import render
from django.urls import reverse
from django.utils.html import format_html

from annotation.access.admin_scope import ProjectScopedAdmin
from annotation.access.memberships import membership_set_status
from annotation.access.tenancy import PM, project_role_grant, scope_to_projects
from annotation.access.tokens import token_create, token_revoke
from annotation.access.usernames import username_normalize
from annotation.core.errors import ClipwiseError
from annotation.core.jobs import publish
from annotation.labeling.voiding import MAX_REASON_CHARS, judgement_void
from annotation.media.trajectories import trajectory_create_from_upload
from annotation.models import (
    ApiToken,
    Assignment,
    Clip,
    DatasetExport,
    Invitation,
    Judgement,
    JudgementVoid,
    Membership,
    Pair,
    Preference,
    Project,
    Segment,
    Trajectory,
)
from config.celery import TASK_CLIP_RENDER


@admin.register(Project)
class ProjectAdmin(ProjectScopedAdmin):
    """Projects with their clip progress."""

    project_field = "pk"

    list_display = ("name", "environment", "status", "segment_seconds", "votes_per_pair", "clips_ready", "created_at")
    list_filter = ("status", "environment")
    search_fields = ("name",)
    fieldsets = (
        (None, {"fields": ("name", "status", "environment", "mjcf_model", "instructions")}),
        ("Clips", {"fields": ("segment_seconds", "fps", "render_width", "render_height")}),
        (
            "Votes and overlap",
            {"fields": ("votes_per_pair", "max_votes_per_pair", "overlap_fraction", "overlap_votes")},
        ),
        (
            "Qualification and honeypots",
            {
                "fields": (
                    "qualification_size",
                    "qualification_pass_mark",
                    "qualification_cooldown_minutes",
                    "qualification_max_attempts",
                    "honeypot_rate",
                    "honeypot_min_accuracy",
                    "honeypot_min_count",
                )
            },
        ),
        (
            "Integrity: leases, watching, speed",
            {
                "fields": (
                    "max_live_leases",
                    "require_watching",
                    "min_decision_ms",
                    "too_fast_window",
                    "too_fast_share",
                )
            },
        ),
        (
            "Selection, leases, agreement, cost",
            {
                "fields": (
                    "selection_strategy",
                    "random_phase_pairs",
                    "lease_minutes",
                    "alpha_target",
                    "price_per_comparison",
                    "aggregation_method",
                )
            },
        ),
        (
            "Quotas (the site's CLIPWISE_UPLOAD_MAX_BYTES caps the upload size)",
            {"fields": ("max_upload_mib", "max_segments_per_upload", "max_segments", "max_render_frames_queued")},
        ),
    )

    def get_queryset(self, request):
        return (
            super()
            .get_queryset(request)
            .annotate(
                _ready=Count("segments__clip", filter=Q(segments__clip__status=Clip.Status.READY)),
                _total=Count("segments__clip"),
            )
        )

    @admin.display(description="clips ready")
    def clips_ready(self, obj: Project) -> str:
        return f"{obj._ready} / {obj._total}"

    def save_model(self, request, obj, form, change):
        if not change:
            obj.created_by = request.user
        super().save_model(request, obj, form, change)
        if not change:  # its creator is its PM
            project_role_grant(project=obj, user=request.user, role=Membership.Role.PM)


class TrajectoryUploadForm(forms.ModelForm):
    """Add form: an .npz file validated by the upload service, not saved raw."""

    upload = forms.FileField(help_text="An .npz with qpos, qvel, actions, observations (+ rewards, successes).")
    accept_warnings = forms.BooleanField(
        required=False,
        label="Accept plausibility warnings",
        help_text="Store the trajectory even if its states look implausible (joints far outside their limits, "
        "a body height the robot never reaches). Tick it only after checking the warnings shown.",
    )

    class Meta:
        model = Trajectory
        fields = ("project", "source", "policy_name", "training_step")

    def clean(self):
        cleaned = super().clean()
        if self.errors:
            return cleaned
        try:
            self.instance = trajectory_create_from_upload(
                project=cleaned["project"],
                fileobj=cleaned["upload"],
                source=cleaned["source"],
                policy_name=cleaned.get("policy_name") or "",
                training_step=cleaned.get("training_step"),
                user=getattr(self, "_user", None),
                accept_warnings=bool(cleaned.get("accept_warnings")),
            )
        except ClipwiseError as exc:
            if exc.code == "implausible_states":
                self.add_error("accept_warnings", "Tick this box to store it anyway.")
            raise forms.ValidationError(exc.message) from exc
        return cleaned


@admin.register(Trajectory)
class TrajectoryAdmin(ProjectScopedAdmin):
    """Trajectories; adding one uploads and validates an .npz."""

    list_display = ("id", "project", "source", "policy_name", "length", "true_return", "created_at")
    list_filter = ("project", "source")
    search_fields = ("policy_name", "sha256")
    readonly_fields = ("sha256", "length", "obs_dim", "act_dim", "has_rewards", "has_successes", "true_return", "data")

    def get_form(self, request, obj=None, change=False, **kwargs):
        if obj is None:
            kwargs["form"] = TrajectoryUploadForm
            form = super().get_form(request, obj, change, **kwargs)
            form._user = request.user
            return form
        return super().get_form(request, obj, change, **kwargs)

    def get_fields(self, request, obj=None):
        if obj is None:
            return ("project", "source", "policy_name", "training_step", "upload", "accept_warnings")
        return super().get_fields(request, obj)

    def get_readonly_fields(self, request, obj=None):
        return () if obj is None else self.readonly_fields

    def save_model(self, request, obj, form, change):
        if change:
            super().save_model(request, obj, form, change)
        else:
            messages.info(
                request, f"Stored {obj.length} steps in {obj.segments.count()} segments; clips are rendering."
            )
            for warning in getattr(obj, "warnings", []):
                messages.warning(request, f"Accepted warning: {warning}")


@admin.register(Segment)
class SegmentAdmin(ProjectScopedAdmin):
    """Segments of trajectories."""

    list_display = ("id", "project", "trajectory", "start", "length", "true_return", "success")
    list_filter = ("project",)
    raw_id_fields = ("trajectory",)


@admin.action(description="Render again")
def rerender(modeladmin, request, queryset):
    """Reset the chosen clips to pending and queue their renders."""
    ids = list(queryset.exclude(status=Clip.Status.RENDERING).values_list("pk", flat=True))
    Clip.objects.filter(pk__in=ids).update(status=Clip.Status.PENDING, error="")
    for clip_id in ids:  # a broker that is down is logged; the pending clips are the outbox the sweep sends
        publish(TASK_CLIP_RENDER, clip_id)
    messages.info(request, f"Queued {len(ids)} clips for rendering.")


def _clip_file_url(clip: Clip, file: str) -> str:
    """The PM-only URL of a clip's file (nothing under /media/ is public)."""
    return reverse("pm-clip-media", args=[clip.segment.project_id, clip.pk, file])


@admin.register(Clip)
class ClipAdmin(ProjectScopedAdmin):
    """Rendered clips with a preview, their status and errors."""

    project_field = "segment__project"

    list_display = ("id", "segment", "status", "attempts", "render_seconds", "preview", "updated_at")
    list_filter = ("status", "segment__project")
    readonly_fields = ("token", "preview_video", "error", "attempts", "render_seconds", "n_frames", "duration_s")
    raw_id_fields = ("segment",)
    list_select_related = ("segment",)  # the previews' URLs name the segment's project
    actions = [rerender]

    @admin.display(description="poster")
    def preview(self, obj: Clip):
        if obj.poster:
            return format_html('<img src="{}" width="64" height="64" alt="">', _clip_file_url(obj, "poster"))
        return "—"

    @admin.display(description="video")
    def preview_video(self, obj: Clip):
        if obj.video:
            return format_html('<video src="{}" controls loop muted width="256"></video>', _clip_file_url(obj, "video"))
        return "—"


@admin.register(Membership)
class MembershipAdmin(ProjectScopedAdmin):
    """Who is on which project in which role (PM, ML engineer, annotator); pause, resume or remove annotators."""

    list_display = ("user", "project", "role", "status", "status_reason", "qualified_at", "admitted_at")
    list_filter = ("project", "role", "status")
    search_fields = ("user__username",)
    actions = ["pause", "resume", "remove"]

    def _set(self, request, queryset, status, reason=""):
        for m in queryset:
            membership_set_status(membership=m, status=status, reason=reason)
        messages.info(request, f"{queryset.count()} annotators now {status}.")

    @admin.action(description="Pause the chosen annotators")
    def pause(self, request, queryset):
        self._set(request, queryset, Membership.Status.PAUSED, f"Paused by {request.user.username}")

    @admin.action(description="Resume the chosen annotators")
    def resume(self, request, queryset):
        self._set(request, queryset, Membership.Status.ACTIVE)

    @admin.action(description="Remove the chosen annotators from the project")
    def remove(self, request, queryset):
        self._set(request, queryset, Membership.Status.REMOVED, f"Removed by {request.user.username}")


@admin.register(Invitation)
class InvitationAdmin(ProjectScopedAdmin):
    """Sign-up links; the link to send is shown on each row."""

    list_display = ("project", "email", "uses", "max_uses", "expires_at", "link")
    list_filter = ("project",)
    readonly_fields = ("token", "uses", "link")
    fields = ("project", "email", "max_uses", "expires_at", "token", "uses", "link")

    @admin.display(description="sign-up link")
    def link(self, obj: Invitation):
        return f"/join/{obj.token}/" if obj.token else "—"

    def save_model(self, request, obj, form, change):
        if not obj.token:
            import secrets

            obj.token = secrets.token_urlsafe(24)
            obj.created_by = request.user
        super().save_model(request, obj, form, change)


class JudgementInline(admin.TabularInline):
    """A pair's judgements, voided ones included (marked), read-only."""

    model = Judgement
    extra = 0
    can_delete = False
    fields = ("annotator", "choice", "left_is_a", "decision_ms", "late", "flagged", "voided", "created_at")
    readonly_fields = fields

    def get_queryset(self, request):
        return Judgement.with_voided.filter(pair__in=super().get_queryset(request).values("pair")).select_related(
            "annotator", "void"
        )

    @admin.display(description="voided", boolean=True)
    def voided(self, obj: Judgement) -> bool:
        return hasattr(obj, "void")

    def has_add_permission(self, request, obj=None):
        return False

    def has_change_permission(self, request, obj=None):
        return False


@admin.register(Pair)
class PairAdmin(ProjectScopedAdmin):
    """Pairs with their votes and judgements."""

    list_display = ("id", "project", "kind", "votes", "required_votes", "priority", "state", "created_at")
    list_filter = ("project", "kind", "state")
    raw_id_fields = ("segment_a", "segment_b")
    readonly_fields = ("votes", "completed_at")
    inlines = [JudgementInline]


class VoidForm(forms.Form):
    """The reason asked for by the admin's void action."""

    reason = forms.CharField(
        widget=forms.Textarea(attrs={"rows": 3, "cols": 80}),
        max_length=MAX_REASON_CHARS,
        help_text="Why these votes should no longer count. Kept with each void for good; the annotators do not see it.",
    )


class ReadOnlyAdmin(ProjectScopedAdmin):
    """Rows nobody adds, changes or deletes in the admin, superusers included: history and what is derived from it."""

    def has_add_permission(self, request):
        return False

    def has_change_permission(self, request, obj=None):
        return False

    def has_delete_permission(self, request, obj=None):
        return False


class VoidedFilter(admin.SimpleListFilter):
    """Judgements that count, or those a PM voided."""

    title = "voided"
    parameter_name = "voided"

    def lookups(self, request, model_admin):
        return (("no", "Counting"), ("yes", "Voided"))

    def queryset(self, request, queryset):
        if self.value() in ("yes", "no"):
            return queryset.filter(void__isnull=self.value() == "no")
        return queryset


@admin.register(Judgement)
class JudgementAdmin(ReadOnlyAdmin):
    """Every answer, in segment terms, with its screen order: append-only, so read-only for everyone.

    A wrong vote is voided (with a reason), never edited or deleted; voided ones stay listed.
    """

    project_field = "pair__project"

    list_display = (
        "id", "pair", "annotator", "choice", "left_is_a", "decision_ms", "late", "flagged", "voided", "created_at",
    )  # fmt: skip
    list_filter = ("pair__project", VoidedFilter, "choice", "flagged", "late")
    search_fields = ("annotator__username",)
    raw_id_fields = ("pair", "slot", "assignment", "annotator")
    list_select_related = ("annotator", "pair", "void")
    actions = ["void", "clear_flag"]

    def get_queryset(self, request):
        return scope_to_projects(
            Judgement.with_voided.select_related("annotator", "pair", "void"),
            user=request.user,
            roles=(PM,),
            field=self.project_field,
        )

    @admin.display(description="voided", boolean=True)
    def voided(self, obj: Judgement) -> bool:
        return hasattr(obj, "void")

    def has_void_permission(self, request) -> bool:
        return request.user.has_perm("annotation.add_judgementvoid")

    def has_review_permission(self, request) -> bool:
        return request.user.has_perm("annotation.change_judgement")

    @admin.action(
        description="Void the chosen judgements (they stop counting; asks for a reason)", permissions=["void"]
    )
    def void(self, request, queryset):
        form = VoidForm(request.POST if "apply" in request.POST else None)
        if form.is_bound and form.is_valid():
            done, refused = 0, []
            for judgement_id in queryset.values_list("pk", flat=True):
                try:
                    judgement_void(judgement_id=judgement_id, author=request.user, reason=form.cleaned_data["reason"])
                    done += 1
                except ClipwiseError as exc:
                    refused.append(f"judgement {judgement_id}: {exc.message}")
            messages.info(request, f"Voided {done} judgements; their pairs are open for replacement votes.")
            for line in refused:
                messages.warning(request, line)
            return None
        return render(
            request,
            "admin/annotation/judgement/void_confirm.html",
            {
                **self.admin_site.each_context(request),
                "title": "Void judgements",
                "opts": self.model._meta,
                "judgements": queryset,
                "form": form,
                "action_checkbox_name": admin.helpers.ACTION_CHECKBOX_NAME,
            },
        )

    @admin.action(description="Mark the chosen judgements reviewed (clear the flag)", permissions=["review"])
    def clear_flag(self, request, queryset):
        n = Judgement.with_voided.filter(pk__in=queryset.values("pk"), flagged=True).update(flagged=False)
        messages.info(request, f"{n} judgements marked reviewed.")


@admin.register(JudgementVoid)
class JudgementVoidAdmin(ReadOnlyAdmin):
    """Voids: who took which vote out and why. Made by the judgements' void action; never changed or deleted."""

    project_field = "judgement__pair__project"

    list_display = ("judgement", "project", "author", "reason", "created_at")
    list_filter = ("judgement__pair__project",)
    search_fields = ("reason", "author__username", "judgement__annotator__username")
    list_select_related = ("judgement__pair__project", "judgement__annotator", "author")

    @admin.display(description="project")
    def project(self, obj: JudgementVoid):
        return obj.judgement.pair.project


@admin.register(Preference)
class PreferenceAdmin(ReadOnlyAdmin):
    """Aggregated preferences: derived from the votes (labeling.aggregation), corrected by voiding a vote."""

    project_field = "pair__project"

    list_display = (
        "pair",
        "outcome",
        "mu_a",
        "votes_a",
        "votes_b",
        "votes_equal",
        "votes_cant_tell",
        "agreement",
        "method",
    )
    list_filter = ("pair__project", "outcome", "method")
    raw_id_fields = ("pair",)


@admin.register(Assignment)
class AssignmentAdmin(ProjectScopedAdmin):
    """Leases."""

    project_field = "pair__project"

    list_display = ("id", "pair", "annotator", "state", "left_is_a", "leased_at", "expires_at")
    list_filter = ("pair__project", "state")
    raw_id_fields = ("pair", "annotator")


class ApiTokenAddForm(forms.ModelForm):
    """Add form: the token is made by the token service, which refuses users outside the PM/ML roles."""

    class Meta:
        model = ApiToken
        fields = ("user", "name", "can_read", "can_write", "expires_at")

    def clean(self):
        cleaned = super().clean()
        if self.errors:
            return cleaned
        try:
            self.instance, self.secret = token_create(
                user=cleaned["user"],
                name=cleaned["name"],
                can_read=cleaned.get("can_read", False),
                can_write=cleaned.get("can_write", False),
                expires_at=cleaned.get("expires_at"),
            )
        except ClipwiseError as exc:
            raise forms.ValidationError(exc.message) from exc
        return cleaned


@admin.action(description="Revoke the chosen tokens")
def revoke_tokens(modeladmin, request, queryset):
    """Revoke tokens; revoked ones stay listed."""
    for token in queryset:
        token_revoke(token=token, by=request.user)
    messages.info(request, f"Revoked {queryset.count()} tokens.")


@admin.register(ApiToken)
class ApiTokenAdmin(admin.ModelAdmin):
    """REST API tokens of PMs and ML engineers: only a hash is stored; the secret is shown once, on creation."""

    list_display = (
        "prefix",
        "name",
        "user",
        "can_read",
        "can_write",
        "created_at",
        "last_used_at",
        "expires_at",
        "revoked_at",
    )
    list_filter = ("can_write", "revoked_at")
    search_fields = ("name", "prefix", "user__username")
    readonly_fields = (
        "user",
        "prefix",
        "key_hash",
        "can_read",
        "can_write",
        "created_at",
        "last_used_at",
        "expires_at",
        "revoked_at",
    )
    actions = [revoke_tokens]

    @staticmethod
    def _people(request):
        """A non-superuser's own account and the people on the projects they manage."""
        on_their_projects = scope_to_projects(Membership.objects.all(), user=request.user, roles=(PM,))
        return User.objects.filter(Q(pk=request.user.pk) | Q(pk__in=on_their_projects.values("user_id")))

    def get_queryset(self, request):
        queryset = super().get_queryset(request)
        return queryset if request.user.is_superuser else queryset.filter(user__in=self._people(request))

    def formfield_for_foreignkey(self, db_field, request, **kwargs):
        if db_field.name == "user" and not request.user.is_superuser:
            kwargs["queryset"] = self._people(request)
        return super().formfield_for_foreignkey(db_field, request, **kwargs)

    def get_form(self, request, obj=None, change=False, **kwargs):
        if obj is None:
            kwargs["form"] = ApiTokenAddForm
        return super().get_form(request, obj, change, **kwargs)

    def get_readonly_fields(self, request, obj=None):
        return () if obj is None else self.readonly_fields

    def get_fields(self, request, obj=None):
        if obj is None:
            return ("user", "name", "can_read", "can_write", "expires_at")
        return ("name", *self.readonly_fields)

    def save_model(self, request, obj, form, change):
        if change:
            super().save_model(request, obj, form, change)
        else:
            messages.warning(request, f"Token created. Copy the secret now, it is not shown again: {form.secret}")


@admin.register(DatasetExport)
class DatasetExportAdmin(ProjectScopedAdmin):
    """Dataset exports: immutable snapshots, built by a worker."""

    list_display = ("project", "version", "format", "status", "progress", "size_bytes", "created_by", "created_at")
    list_filter = ("project", "status", "format")
    readonly_fields = [f.name for f in DatasetExport._meta.fields]

    def has_add_permission(self, request):
        return False

    def has_change_permission(self, request, obj=None):
        return False


# --- Users: only superusers reach these pages (no role holds an auth permission: access.roles) ---


def _clean_username(form) -> str:
    try:
        return username_normalize(form.cleaned_data.get("username", ""))
    except ClipwiseError as exc:
        raise forms.ValidationError(exc.message, code=exc.code) from exc


class ClipwiseUserCreationForm(AdminUserCreationForm):
    """The admin's new-user form with the sign-up's username rule (access.usernames)."""

    def clean_username(self):
        self.cleaned_data["username"] = _clean_username(self)
        return super().clean_username()


class ClipwiseUserChangeForm(UserChangeForm):
    """The admin's user form with the sign-up's username rule (access.usernames)."""

    def clean_username(self):
        return _clean_username(self)


admin.site.unregister(User)


@admin.register(User)
class ClipwiseUserAdmin(UserAdmin):
    """Django's user admin, with usernames checked as at sign-up."""

    form = ClipwiseUserChangeForm
    add_form = ClipwiseUserCreationForm
