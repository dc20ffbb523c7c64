"""Clip sizes and headers say nothing: two real clips of very different motion are the same size and served alike."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import av  # noqa: E402
import cv2  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from django.core.files import File  # noqa: E402
from django.core.files.storage import default_storage  # noqa: E402
from django.test import Client  # noqa: E402

from annotation.models import Clip, Pair  # noqa: E402
from annotation.rendering.encode import clip_padded_size, poster_padded_size  # noqa: E402
from annotation.rendering.renderer import RenderConfig, get_renderer  # noqa: E402
from annotation.sim.envs import env_spec  # noqa: E402
from annotation.sim.policies import make_policy  # noqa: E402
from annotation.sim.rollout import rollout  # noqa: E402

ENV = "HalfCheetah-v5"
STEPS = 30  # 1.5 s: the default segment


@pytest.fixture(scope="module")
def two_clips(tmp_path_factory):
    """A steady forward gait and random flailing, rendered with the default settings."""
    renderer = get_renderer(ENV, RenderConfig())
    out = {}
    for policy in ("gait", "random"):
        traj = rollout(ENV, make_policy(policy, ENV), steps=STEPS, rng=np.random.default_rng(3))
        out[policy] = renderer.render_segment(
            traj.qpos, traj.qvel, src_dt=env_spec(ENV).dt, out_dir=tmp_path_factory.mktemp(policy)
        )
    return out


def test_clips_of_very_different_motion_have_the_same_byte_length(two_clips):
    gait, rand = two_clips["gait"], two_clips["random"]
    assert gait.n_frames == rand.n_frames == 45
    sizes = {p: r.video_path.stat().st_size for p, r in two_clips.items()}
    assert sizes["gait"] == sizes["random"] == clip_padded_size(bitrate=236_000, n_frames=45, fps=30), sizes
    posters = {p: r.poster_path.stat().st_size for p, r in two_clips.items()}
    assert posters["gait"] == posters["random"] == poster_padded_size(width=256, height=256), posters


def test_padded_clips_still_play_and_posters_still_decode(two_clips):
    for result in two_clips.values():
        with av.open(str(result.video_path)) as container:
            frames = [f.to_ndarray(format="rgb24") for f in container.decode(video=0)]
        assert len(frames) == result.n_frames
        assert frames[0].shape == (256, 256, 3) and frames[0].std() > 10
        poster = cv2.imread(str(result.poster_path))
        assert poster is not None and poster.shape == (256, 256, 3)


@pytest.mark.django_db
def test_both_sides_of_a_lease_are_served_with_identical_headers(two_clips):
    from annotation.labeling.pairs import pair_create

    from factories import make_project, make_qualified, make_ready_segments, make_user

    project = make_project()
    seg_a, seg_b = make_ready_segments(project, 2)
    for segment, result in ((seg_a, two_clips["gait"]), (seg_b, two_clips["random"])):
        names = {}
        for field, path in (("video", result.video_path), ("poster", result.poster_path)):
            with open(path, "rb") as fh:
                names[field] = default_storage.save(f"clips/test-constant/{segment.pk}/{path.name}", File(fh))
        Clip.objects.filter(segment=segment).update(**names)
    pair_create(project=project, segment_a=seg_a, segment_b=seg_b, kind=Pair.Kind.PRODUCTION)
    user = make_user("watcher")
    make_qualified(user, project)
    client = Client()
    client.force_login(user)
    lease = client.post(f"/api/v1/projects/{project.pk}/next-pair").json()
    for file, content_type in (("video", "video/mp4"), ("poster", "image/jpeg")):
        for headers in ({}, {"HTTP_RANGE": "bytes=0-"}, {"HTTP_RANGE": "bytes=100-999"}):
            left, right = (client.get(lease[side][file], **headers) for side in ("left", "right"))
            assert left.status_code == right.status_code and left.status_code in (200, 206)
            assert dict(left.headers) == dict(right.headers), (file, headers)
            assert left["Content-Type"] == content_type
            for header in ("ETag", "Last-Modified", "Content-Disposition"):
                assert header not in left, header
        assert b"".join(left.streaming_content if left.streaming else [left.content]) != b""
