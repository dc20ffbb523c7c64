"""Factories and small helpers for tests: real rows made through the real services."""

import io
import time

import numpy as np
import pytest
from django.contrib.auth import get_user_model
from django.contrib.auth.models import Group

from annotation.models import Project
from annotation.sim.envs import env_spec


def make_project(**overrides) -> Project:
    """A HalfCheetah project with a unique name; any field can be overridden."""
    make_project.counter += 1
    fields = {"name": f"Test project {make_project.counter}", "environment": "HalfCheetah-v5"}
    fields.update(overrides)
    return Project.objects.create(**fields)


make_project.counter = 0


def make_user(username: str, *, role: str | None = None, password: str = "test-pass-123", **fields):
    """A user, optionally in one of the role groups."""
    user = get_user_model().objects.create_user(username=username, password=password, **fields)
    if role:
        group, _ = Group.objects.get_or_create(name=role)
        user.groups.add(group)
    return user


def trajectory_arrays(env_id: str = "HalfCheetah-v5", steps: int = 90, *, seed: int = 0) -> dict[str, np.ndarray]:
    """Valid trajectory arrays for env_id with random (but finite, well-shaped) content."""
    spec = env_spec(env_id)
    rng = np.random.default_rng(seed)
    return {
        "qpos": rng.normal(scale=0.1, size=(steps, spec.nq)),
        "qvel": rng.normal(scale=0.1, size=(steps, spec.nv)),
        "observations": rng.normal(size=(steps, spec.obs_dim)).astype(np.float32),
        "actions": rng.uniform(-1, 1, size=(steps, spec.act_dim)).astype(np.float32),
        "rewards": rng.normal(size=steps).astype(np.float32),
    }


def npz_bytes(**arrays) -> bytes:
    """Pack arrays into .npz bytes, as an ML engineer would with np.savez."""
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def wait_until(predicate, *, timeout: float = 60.0, interval: float = 0.2, what: str = "condition"):
    """Poll predicate() until it returns a truthy value, or fail the test after timeout seconds."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(interval)
    pytest.fail(f"timed out after {timeout:.0f} s waiting for {what}")


def make_ready_segments(project, n: int, *, seed: int = 0):
    """n segments of a real uploaded trajectory whose clips are marked ready.

    The clips point at one small placeholder file instead of rendered media: tests of
    leasing and voting need ready clips, not pictures (rendering has its own tests).
    """
    from django.core.files.base import ContentFile
    from django.core.files.storage import default_storage

    from annotation.models import Clip
    from annotation.services.trajectories import segment_steps, trajectory_create_from_upload

    steps = segment_steps(project) * n
    traj = trajectory_create_from_upload(project=project, fileobj=npz_bytes(**trajectory_arrays(project.environment, steps, seed=seed)))
    name = "test-placeholders/clip.bin"
    if not default_storage.exists(name):
        default_storage.save(name, ContentFile(b"placeholder"))
    Clip.objects.filter(segment__trajectory=traj).update(
        status=Clip.Status.READY, video=name, poster=name, frames=name, fps=30, duration_s=1.5, n_frames=45, width=256, height=256
    )
    return list(traj.segments.order_by("start"))


def make_qualified(user, project):
    """Admit the user to the project as a qualified annotator."""
    from django.utils import timezone

    from annotation.models import Membership

    membership, _ = Membership.objects.get_or_create(project=project, user=user)
    membership.qualified_at = timezone.now()
    membership.save()
    return membership
