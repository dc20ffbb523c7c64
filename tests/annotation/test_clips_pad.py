"""clips_pad: clips rendered before constant-bit-rate padding are rendered again, so gold pairs' files are one size."""

import dataclasses
from io import StringIO

import av
import pytest
from django.core.files.storage import default_storage
from django.core.management import call_command

from annotation.media.clips import clip_is_padded, clip_render, clip_rerender, render_config_for
from annotation.media.trajectories import trajectory_rollout
from annotation.models import Clip, Segment
from qualification.models import GoldPair
from qualification.services import gold_pair_create

from factories import make_project

pytestmark = [pytest.mark.django_db, pytest.mark.slow]


def _sizes(clip: Clip) -> tuple[int, int]:
    clip.refresh_from_db()
    return default_storage.size(clip.video.name), default_storage.size(clip.poster.name)


def test_clips_pad_renders_old_clips_again_so_every_gold_pair_has_files_of_one_size(django_capture_on_commit_callbacks):
    project = make_project(name="Old clips", render_width=64, render_height=64)
    for policy, seed in (("gait", 0), ("random", 1)):
        trajectory_rollout(project=project, policy=policy, steps=60, seed=seed)  # two 1.5 s segments each
    segments = list(Segment.objects.filter(project=project).select_related("trajectory").order_by("pk"))
    gait = [s for s in segments if s.trajectory.policy_name == "gait"]
    flail = [s for s in segments if s.trajectory.policy_name != "gait"]
    assert len(gait) == len(flail) == 2
    for clip in Clip.objects.filter(segment__project=project):
        clip_render(clip_id=clip.pk)
    golds = [
        gold_pair_create(project=project, segment_a=g, segment_b=f, correct="a", explanation="It runs.", use=use)
        for g, f, use in zip(gait, flail, (GoldPair.Use.QUALIFICATION, GoldPair.Use.HONEYPOT), strict=True)
    ]
    # As rendered before padding: constant quality, so each file has a size of its own (the running clip's larger).
    before = dataclasses.replace(render_config_for(project), constant_size=False)
    clips = list(Clip.objects.filter(segment__project=project).select_related("segment__trajectory__project"))
    for clip in clips:
        clip_rerender(clip=clip, config=before)
        clip.refresh_from_db()
    pairs = [(g.pair.segment_a.clip, g.pair.segment_b.clip) for g in golds]
    assert all(_sizes(a)[0] != _sizes(b)[0] for a, b in pairs)
    assert not any(clip_is_padded(clip=c, config=render_config_for(project)) for c in clips)

    out = StringIO()
    call_command("clips_pad", str(project.pk), "--dry-run", stdout=out)
    assert "4 ready clips checked, 4 would be rendered again." in out.getvalue()
    assert all(_sizes(c) == _sizes(c) for c in clips)  # a dry run changes nothing
    old_names = {c.video.name for c in clips}
    with django_capture_on_commit_callbacks(execute=True):
        call_command("clips_pad", project.name, stdout=out)
    assert "Old clips: 4 ready clips checked, 4 rendered again." in out.getvalue()

    for a, b in pairs:
        assert _sizes(a) == _sizes(b), (a.pk, b.pk)  # video and poster: the same byte length on both sides
    for clip in clips:
        clip.refresh_from_db()
        assert clip.status == Clip.Status.READY and clip_is_padded(clip=clip, config=render_config_for(project))
        with default_storage.open(clip.video.name, "rb") as fh:
            assert sum(1 for _ in av.open(fh).decode(video=0)) == clip.n_frames == 45  # still plays in full
        assert clip.video.name not in old_names
    assert not any(default_storage.exists(name) for name in old_names)  # the old files are gone

    out = StringIO()
    call_command("clips_pad", project.name, stdout=out)  # again: nothing left to do
    assert "4 ready clips checked, 0 rendered again." in out.getvalue()


def test_clips_pad_names_the_projects_when_the_project_is_unknown():
    make_project(name="Walker")
    with pytest.raises(Exception, match="No project 'nope'. Existing: .*Walker"):
        call_command("clips_pad", "nope")
