"""Forms of the PM pages: they parse and show fields; the writes go through the services."""

from django import forms

from annotation.media.quotas import QUOTA_MAXIMA
from annotation.models import Project
from annotation.quality.project_settings import PROJECT_CREATE_ONLY_FIELDS, PROJECT_FORM_FIELDS

HELP = {
    "criterion": "One line annotators always see above the clips: “Pick the clip where the robot …”.",
    "instructions": "Markdown. Shown before the qualification test and one key away while labeling.",
    "votes_per_pair": "Answers each pair collects before its majority becomes a preference (new pairs).",
    "overlap_fraction": "Share of new pairs that everyone answers, to measure agreement (0 to 1).",
    "honeypot_rate": "Share of served pairs that are gold pairs in disguise (0 to 1).",
    "qualification_size": "Gold pairs in the qualification test.",
    "qualification_pass_mark": "Share of test answers that must be right; the score must be above it (0 to 1).",
    "qualification_cooldown_minutes": "Wait between two attempts at the test.",
    "qualification_max_attempts": "Attempts an annotator gets at the test.",
    "lease_minutes": "How long a served pair is held for one annotator before it goes back to the pool.",
    "price_per_comparison": "Paid per judgement by a person.",
    "currency": "Three-letter code, for example USD or EUR.",
    "max_upload_mib": "Largest trajectory file one upload may send.",
    "max_segments_per_upload": "Most segments (clips to render) one trajectory may make; a longer one is refused.",
    "max_segments": "Most segments the project may hold in all.",
    "max_render_frames_queued": "Most video frames waiting for the render workers at once (36,000 are 800 clips "
    "of 1.5 s at 30 fps); uploads are refused until the queue drains.",
}


def _share(label: str) -> forms.FloatField:
    return forms.FloatField(
        label=label, min_value=0, max_value=1, widget=forms.NumberInput(attrs={"step": "0.01", "min": "0", "max": "1"})
    )


class ProjectForm(forms.ModelForm):
    """The project's settings a PM may change; the environment only when the project is created."""

    votes_per_pair = forms.IntegerField(label="Votes per pair", min_value=1, max_value=50)
    overlap_fraction = _share("Overlap share")
    honeypot_rate = _share("Honeypot share")
    qualification_size = forms.IntegerField(label="Test size (gold pairs)", min_value=1, max_value=200)
    qualification_pass_mark = _share("Pass mark")
    qualification_cooldown_minutes = forms.IntegerField(label="Cooldown between attempts (minutes)", min_value=0)
    qualification_max_attempts = forms.IntegerField(label="Attempts allowed", min_value=1, max_value=100)
    lease_minutes = forms.IntegerField(label="Lease time (minutes)", min_value=1, max_value=240)
    max_upload_mib = forms.IntegerField(label="Largest upload (MiB)", min_value=1)
    max_segments_per_upload = forms.IntegerField(
        label="Segments per upload", min_value=1, max_value=QUOTA_MAXIMA["max_segments_per_upload"]
    )
    max_segments = forms.IntegerField(
        label="Segments in the project", min_value=1, max_value=QUOTA_MAXIMA["max_segments"]
    )
    max_render_frames_queued = forms.IntegerField(
        label="Frames queued for rendering", min_value=1, max_value=QUOTA_MAXIMA["max_render_frames_queued"]
    )
    price_per_comparison = forms.DecimalField(
        label="Price per comparison", min_value=0, max_value=9999, decimal_places=4, max_digits=8
    )

    class Meta:
        model = Project
        fields = list(PROJECT_CREATE_ONLY_FIELDS + PROJECT_FORM_FIELDS)
        widgets = {
            "criterion": forms.TextInput(attrs={"placeholder": "runs forward faster and more smoothly"}),
            "instructions": forms.Textarea(attrs={"rows": 14, "data-markdown-source": ""}),
            "currency": forms.TextInput(attrs={"size": 3, "maxlength": 3}),
        }
        labels = {"criterion": "Task criterion (what “better” means)"}

    def __init__(self, *args, creating: bool, **kwargs):
        super().__init__(*args, **kwargs)
        if not creating:
            for name in PROJECT_CREATE_ONLY_FIELDS:
                del self.fields[name]
        for name, field in self.fields.items():
            field.help_text = HELP.get(name, field.help_text)
            if name in self.declared_fields:  # declared fields do not take the model's value by themselves
                self.initial.setdefault(name, getattr(self.instance, name))

    def clean_currency(self) -> str:
        """Three letters, upper case."""
        code = (self.cleaned_data.get("currency") or "").strip().upper()
        if len(code) != 3 or not code.isalpha():
            raise forms.ValidationError("Write the currency as its three-letter code, for example USD or EUR.")
        return code

    def _post_clean(self):
        """Type checks only: the service runs the model's rules and says which field broke one."""


class InvitationForm(forms.Form):
    """A new sign-up link: how many may join with it, and until when."""

    max_uses = forms.IntegerField(
        label="Capacity",
        required=False,
        widget=forms.NumberInput(attrs={"min": "1"}),  # below 1 is refused by invitation_create, with its reason
        help_text="How many people may join with this link; empty: no limit.",
    )
    expires_at = forms.DateTimeField(
        label="Expires",
        required=False,
        widget=forms.DateTimeInput(attrs={"type": "datetime-local"}),
        help_text="UTC; empty: never.",
    )


class InvitationEmailForm(forms.Form):
    """Single-use links mailed to a list of addresses."""

    emails = forms.CharField(
        label="Email addresses",
        widget=forms.Textarea(attrs={"rows": 4, "placeholder": "ada@example.org, bo@example.org"}),
        help_text="One per line, or separated by commas. Each gets a link for one person.",
    )
    expires_at = forms.DateTimeField(
        label="Expires",
        required=False,
        widget=forms.DateTimeInput(attrs={"type": "datetime-local"}),
        help_text="UTC; empty: never.",
    )


#: The PM's answer on the gold page, in screen terms: the left clip is the pair's segment A.
GOLD_BETTER = (("left", "The left clip is better"), ("right", "The right clip is better"), ("equal", "About equal"))
GOLD_CORRECT = {"left": "a", "right": "b", "equal": "equal"}


class GoldPairForm(forms.Form):
    """A new gold pair: two of the project's rendered clips, the better side, its pool and a one-line explanation."""

    left = forms.IntegerField(label="Left clip", widget=forms.Select)
    right = forms.IntegerField(label="Right clip", widget=forms.Select)
    better = forms.ChoiceField(label="Which is better?", choices=GOLD_BETTER, widget=forms.RadioSelect)
    use = forms.ChoiceField(
        label="Pool",
        widget=forms.RadioSelect,
        help_text="Test items and honeypots never share a pair: an annotator who saw the test cannot spot a honeypot.",
    )
    explanation = forms.CharField(
        label="Explanation",
        max_length=300,
        widget=forms.TextInput(attrs={"placeholder": "The left clip runs forward; the right one flails in place."}),
        help_text="One line; annotators see it on their result page when they got this item wrong.",
    )

    def __init__(self, *args, clip_choices: list, pools: list, **kwargs):
        super().__init__(*args, **kwargs)
        empty = [("", "Choose a clip…")]
        self.fields["left"].widget.choices = empty + clip_choices
        self.fields["right"].widget.choices = empty + clip_choices
        self.fields["use"].choices = pools
        self.fields["left"].error_messages["required"] = "Choose the left clip."
        self.fields["right"].error_messages["required"] = "Choose the right clip."
        self.fields["better"].error_messages["required"] = "Say which clip is better (or that they are about equal)."
        self.fields["explanation"].error_messages["required"] = (
            "Write a one-line explanation of the answer; annotators see it after the test."
        )
        for name in ("left", "right"):
            self.fields[name].error_messages["invalid"] = "Choose a clip from the list."

    def clean(self):
        """Two different clips."""
        data = super().clean()
        if data.get("left") is not None and data.get("left") == data.get("right"):
            self.add_error("right", "Pick two different clips: a clip compared with itself has no better side.")
        return data


class GoldReuseForm(forms.Form):
    """How many gold pairs one clip may be in."""

    gold_clip_reuse = forms.IntegerField(
        label="Gold pairs one clip may be in",
        min_value=1,
        max_value=100,
        widget=forms.NumberInput(attrs={"min": "1", "max": "100"}),
        help_text="1 (the default) is safest: a clip that repeats across items tells a bot which side lost before.",
    )
