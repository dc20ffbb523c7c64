"""An uploaded MJCF model: checked when a PM uploads it, then used by the render workers."""

import re
from pathlib import Path

import gymnasium
import numpy as np
import pytest
from django.core.files.base import ContentFile
from django.core.files.uploadedfile import SimpleUploadedFile

from annotation.media.clips import clip_frames
from annotation.media.trajectories import trajectory_rollout
from annotation.models import Clip, Project
from annotation.rendering.mjcf import MjcfError, check_mjcf

from factories import make_project, make_user, wait_until

CHEETAH_XML = (Path(gymnasium.__file__).parent / "envs/mujoco/assets/half_cheetah.xml").read_text()
BOX_XML = """<mujoco><worldbody><body><freejoint/><geom type="box" size="0.1 0.1 0.1"/></body></worldbody></mujoco>"""


def red_cheetah() -> str:
    """HalfCheetah's own model with a red sky and a red floor: same joints, other looks."""
    xml = CHEETAH_XML.replace('rgb1="1 1 1" rgb2="0 0 0" type="skybox"', 'rgb1="1 0 0" rgb2="1 0 0" type="skybox"')
    xml = xml.replace('name="texplane" rgb1="0 0 0" rgb2="0.8 0.8 0.8"', 'name="texplane" rgb1="1 0 0" rgb2="0.9 0 0"')
    assert xml.count('"1 0 0"') >= 3, "half_cheetah.xml changed: update the test's replacements"
    return xml


def test_accepts_the_environments_model_with_other_looks():
    model = check_mjcf(red_cheetah().encode(), "HalfCheetah-v5")
    assert (model.nq, model.nv) == (9, 9)


@pytest.mark.parametrize(
    ("xml", "message"),
    [
        (
            "<mujoco><include file='/etc/hostname'/></mujoco>",
            r"refers to other files \(<include>\)",
        ),
        (
            "<mujoco><asset><mesh name='m' file='../../secret.stl'/></asset></mujoco>",
            r"<mesh file>.*self-contained",
        ),
        ("<mujoco><compiler meshdir='/srv'/></mujoco>", r"<compiler meshdir>"),
        (
            "<mujoco><asset><texture name='t' type='2d' file='/srv/clipwise/floor.png'/></asset></mujoco>",
            r"<texture file>",
        ),
        (
            "<?xml version='1.0'?><!DOCTYPE mujoco [<!ENTITY e \"<include file='/etc/hostname'/>\">]>"
            "<mujoco>&e;</mujoco>",
            r"DOCTYPE.*entities are not allowed",
        ),
        ("<!DOCTYPE mujoco SYSTEM 'file:///etc/passwd'><mujoco/>", r"DOCTYPE"),
        ("<mujoco><extension><plugin plugin='mujoco.sdf.torus'/></extension></mujoco>", r"<extension> \(plugins\)"),
        ("<mujoco xmlns:x='urn:x'><x:include file='/etc/hostname'/></mujoco>", r"with a namespace"),
        ("<mujoco><asset><texture name='t' type='cube' fileright='x.png'/></asset></mujoco>", r"fileright"),
        ("<mujoco><worldbody>", r"not valid XML"),
        ("<robot name='urdf'/>", r"root element is <robot>; an MJCF model starts with <mujoco>"),
        ("<mujoco><worldbody><geom type='nonsense'/></worldbody></mujoco>", r"MuJoCo cannot compile the model"),
        (BOX_XML, r"7 positions \(nq\) and 6 velocities \(nv\), but HalfCheetah-v5 trajectories record 9 and 9"),
    ],
)
def test_refuses_what_the_workers_could_not_render_safely(xml, message):
    with pytest.raises(MjcfError, match=message):
        check_mjcf(xml.encode(), "HalfCheetah-v5")


@pytest.mark.parametrize(
    "xml",
    [
        "<mujoco><include file='/etc/hostname'/></mujoco>",
        "<mujoco><include file='/no/such/dir/x.xml'/></mujoco>",
        "<mujoco><asset><texture name='t' type='2d' file='/etc/hostname'/></asset></mujoco>",
        "<!DOCTYPE m [<!ENTITY e SYSTEM '/etc/hostname'>]><mujoco>&e;</mujoco>",
    ],
)
def test_error_messages_never_name_a_server_path_nor_tell_whether_it_exists(xml):
    with pytest.raises(MjcfError) as caught:
        check_mjcf(xml.encode(), "HalfCheetah-v5")
    assert "/etc" not in str(caught.value) and "/no/such" not in str(caught.value)


def test_mujoco_compile_messages_are_shown_without_paths():
    # A compile error that is not a file reference still reaches the PM, names and line included.
    with pytest.raises(MjcfError, match=r"invalid keyword: 'nonsense' Element 'geom', line 1"):
        check_mjcf(b"<mujoco><worldbody><geom type='nonsense'/></worldbody></mujoco>", "HalfCheetah-v5")


def test_refuses_an_oversized_file_before_parsing_it():
    with pytest.raises(MjcfError, match=r"2.0 MiB; the limit is 2 MiB"):
        check_mjcf(b"<mujoco>" + b" " * (2 * 2**20) + b"</mujoco>", "HalfCheetah-v5")


@pytest.mark.django_db
def test_admin_shows_the_error_and_keeps_the_project_unchanged(client):
    project = make_project()
    client.force_login(make_user("root", is_staff=True, is_superuser=True))
    url = f"/admin/annotation/project/{project.pk}/change/"
    form = client.get(url).context["adminform"].form
    data = {name: form[name].value() for name in form.fields if form[name].value() is not None}
    data = {k: v for k, v in data.items() if k != "mjcf_model"}
    data["mjcf_model"] = SimpleUploadedFile("box.xml", BOX_XML.encode(), content_type="text/xml")
    response = client.post(url, data)
    assert response.status_code == 200
    assert "7 positions (nq) and 6 velocities (nv)" in response.content.decode()
    project.refresh_from_db()
    assert not project.mjcf_model

    data["mjcf_model"] = SimpleUploadedFile("red.xml", red_cheetah().encode(), content_type="text/xml")
    response = client.post(url, data)
    assert response.status_code == 302, (response.context["adminform"].form.errors, response.context.get("errors"))
    project.refresh_from_db()
    assert re.fullmatch(r"models/[0-9a-f]{32}\.xml", project.mjcf_model.name), project.mjcf_model.name
    project.full_clean()  # a stored model is read back from the storage and still passes


@pytest.mark.django_db
def test_a_model_uploaded_as_html_is_stored_as_xml_and_never_served(client):
    project = make_project()
    client.force_login(make_user("root", is_staff=True, is_superuser=True))
    url = f"/admin/annotation/project/{project.pk}/change/"
    form = client.get(url).context["adminform"].form
    data = {name: form[name].value() for name in form.fields if form[name].value() is not None}
    data["mjcf_model"] = SimpleUploadedFile("colours2.html", red_cheetah().encode(), content_type="text/html")
    assert client.post(url, data).status_code == 302
    project.refresh_from_db()
    name = project.mjcf_model.name
    assert re.fullmatch(r"models/[0-9a-f]{32}\.xml", name) and "colours2" not in name

    # Nothing under MEDIA_ROOT is public (issue 15): the stored model is not downloadable at all.
    assert client.get(project.mjcf_model.url).status_code == 404


@pytest.mark.django_db
def test_a_checked_clip_is_sent_inline_and_anything_else_as_an_attachment_never_sniffed(rf, settings, tmp_path):
    from annotation.media.delivery import send_media

    settings.MEDIA_ROOT = tmp_path
    (tmp_path / "clips" / "ab").mkdir(parents=True)
    (tmp_path / "clips" / "ab" / "clip.mp4").write_bytes(b"\x00" * 64)
    (tmp_path / "clips" / "ab" / "page.html").write_bytes(b"<script>alert(1)</script>")
    video = send_media(rf.get("/"), "clips/ab/clip.mp4", content_type="video/mp4")
    assert video["Content-Type"] == "video/mp4" and video["X-Content-Type-Options"] == "nosniff"
    assert "Content-Disposition" not in video
    page = send_media(rf.get("/"), "clips/ab/page.html", content_type="application/octet-stream", attachment=True)
    assert page["Content-Disposition"] == "attachment" and page["X-Content-Type-Options"] == "nosniff"


def test_the_renderer_refuses_a_stored_model_that_reads_files():
    # An upload stored before the check was strict is refused by the worker, not read from disk.
    from annotation.rendering.renderer import ClipRenderer, RenderError

    with pytest.raises(RenderError, match=r"could not load the project's MJCF model.*DOCTYPE"):
        ClipRenderer("HalfCheetah-v5", xml="<!DOCTYPE m [<!ENTITY e SYSTEM '/etc/hostname'>]><mujoco>&e;</mujoco>")


def _mean_rgb(project: Project) -> np.ndarray:
    clip = Clip.objects.get(segment__project=project)
    return clip_frames(clip=clip).reshape(-1, 3).astype(np.float64).mean(axis=0)


@pytest.mark.django_db(transaction=True)
@pytest.mark.worker
@pytest.mark.slow
def test_worker_renders_clips_with_the_uploaded_model(celery_worker):
    plain, custom = make_project(name="plain"), make_project(name="red")
    custom.mjcf_model.save("red.xml", ContentFile(red_cheetah().encode()))
    for project in (plain, custom):
        trajectory_rollout(project=project, policy="gait", steps=30, seed=3)
    wait_until(
        lambda: Clip.objects.filter(segment__project__in=[plain, custom], status=Clip.Status.READY).count() == 2,
        timeout=120,
        what="both clips rendered",
    )
    r, g, b = _mean_rgb(custom)
    assert r > 120 and r > 2 * g and r > 2 * b, f"the red model's clip is not red: mean RGB {r:.0f} {g:.0f} {b:.0f}"
    r, g, b = _mean_rgb(plain)
    assert r < 1.5 * g, f"the environment's own model came out red: mean RGB {r:.0f} {g:.0f} {b:.0f}"
