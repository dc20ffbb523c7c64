"""Trajectories in: validated uploads and policy rollouts, stored atomically, then cut and queued."""

import hashlib
import io
import json
import logging
from pathlib import Path

import numpy as np
from django.conf import settings
from django.core.files.base import ContentFile
from django.db import IntegrityError, transaction

from annotation.core.errors import ClipwiseError
from annotation.media.quotas import quota_check_new_segments, quota_check_upload_bytes, upload_max_bytes
from annotation.media.segments import segment_steps, segments_cut
from annotation.models import Project, Trajectory
from annotation.sim.envs import env_spec
from annotation.sim.policies import make_policy
from annotation.sim.rollout import TrajectoryArrays, rollout, to_npz_bytes
from annotation.sim.validation import TrajectoryInvalid, plausibility_warnings, validate_npz

logger = logging.getLogger(__name__)

#: Largest training_step stored (the column is a signed 64-bit integer).
TRAINING_STEP_MAX = 2**63 - 1
#: How deep a trajectory's metadata may nest, and how large it may be as JSON.
METADATA_MAX_DEPTH = 20
METADATA_MAX_BYTES = 64 * 1024


def _metadata_strings(value, depth: int):
    """Every key and string in a JSON value; raises ClipwiseError when it nests deeper than allowed."""
    if depth > METADATA_MAX_DEPTH:
        raise ClipwiseError(
            f"metadata nests deeper than {METADATA_MAX_DEPTH} levels; flatten it.", field="metadata", code="invalid"
        )
    if isinstance(value, str):
        yield value
    elif isinstance(value, dict):
        for key, item in value.items():
            yield str(key)
            yield from _metadata_strings(item, depth + 1)
    elif isinstance(value, list | tuple):
        for item in value:
            yield from _metadata_strings(item, depth + 1)


def trajectory_metadata_check(metadata) -> dict:
    """A trajectory's metadata if the database can store it: a JSON object, not too deep or large, clean text.

    Raises:
        ClipwiseError: (field metadata) not an object, nested too deep, too large, or holding a NUL
            character or a lone surrogate (PostgreSQL's jsonb stores neither).
    """
    if metadata is None:
        return {}
    if not isinstance(metadata, dict):
        raise ClipwiseError("metadata must be a JSON object.", field="metadata", code="invalid")
    for text in _metadata_strings(metadata, 1):
        if "\x00" in text:
            raise ClipwiseError(
                "metadata holds a NUL character (\\u0000); remove it.", field="metadata", code="invalid"
            )
        try:
            text.encode("utf-8")
        except UnicodeEncodeError:
            raise ClipwiseError(
                "metadata holds a lone surrogate (an unpaired \\ud800-\\udfff escape); send valid Unicode text.",
                field="metadata",
                code="invalid",
            ) from None
    try:
        size = len(json.dumps(metadata, ensure_ascii=False).encode("utf-8"))
    except (TypeError, ValueError) as exc:
        raise ClipwiseError(f"metadata is not JSON ({exc}).", field="metadata", code="invalid") from exc
    if size > METADATA_MAX_BYTES:
        raise ClipwiseError(
            f"metadata is {size} bytes as JSON; the limit is {METADATA_MAX_BYTES}.", field="metadata", code="invalid"
        )
    return metadata


def trajectory_training_step_check(training_step: int | None) -> int | None:
    """A training step the database can store (0 .. 2^63 - 1), or None.

    Raises:
        ClipwiseError: (field training_step) not a whole number or outside that range.
    """
    if training_step is None:
        return None
    if isinstance(training_step, bool) or not isinstance(training_step, int):
        raise ClipwiseError("training_step must be a whole number.", field="training_step", code="invalid")
    if not 0 <= training_step <= TRAINING_STEP_MAX:
        raise ClipwiseError(
            f"training_step must be between 0 and {TRAINING_STEP_MAX} (2^63 - 1).",
            field="training_step",
            code="invalid",
        )
    return training_step


def _store(
    *,
    project: Project,
    arrays: TrajectoryArrays,
    payload: bytes,
    source: str,
    policy_name: str = "",
    training_step: int | None = None,
    metadata: dict | None = None,
    user=None,
    quota_field: str = "file",
) -> Trajectory:
    """Save the file and the rows in one step; on any failure neither is left behind.

    The project's row is locked while its quotas are checked and the rows written, so two uploads
    at once are counted one after the other (annotation.media.quotas).
    """
    metadata = trajectory_metadata_check(metadata)
    training_step = trajectory_training_step_check(training_step)
    sha = hashlib.sha256(payload).hexdigest()
    if Trajectory.objects.filter(project=project, sha256=sha).exists():
        raise ClipwiseError(
            f"This trajectory is already in project {project.name!r} (same content, sha256 {sha[:12]}…).",
            field="file",
            code="duplicate",
        )
    rewards = arrays.rewards
    length = int(arrays.actions.shape[0])
    trajectory = Trajectory(
        project=project,
        source=source,
        sha256=sha,
        length=length,
        obs_dim=int(arrays.observations.shape[1]),
        act_dim=int(arrays.actions.shape[1]),
        has_rewards=rewards is not None,
        has_successes=arrays.successes is not None,
        true_return=float(np.sum(rewards)) if rewards is not None else None,
        policy_name=policy_name[:200],
        training_step=training_step,
        metadata=metadata or {},
        created_by=user if getattr(user, "is_authenticated", False) else None,
    )
    seg_len = segment_steps(project)
    saved_name = None
    try:
        with transaction.atomic():
            locked = Project.objects.select_for_update().get(pk=project.pk)
            quota_check_new_segments(
                project=locked, n_segments=length // seg_len, segment_length=seg_len, field=quota_field
            )
            trajectory.data.save(f"{project.pk}/{sha[:16]}.npz", ContentFile(payload), save=False)
            saved_name = trajectory.data.name
            trajectory.save()
            segments_cut(trajectory=trajectory, arrays=arrays)
    except IntegrityError as exc:
        _delete_file(saved_name)
        raise ClipwiseError(
            f"This trajectory is already in project {project.name!r}.", field="file", code="duplicate"
        ) from exc
    except BaseException:
        _delete_file(saved_name)
        raise
    logger.info("stored trajectory %s (%s, %s steps)", trajectory.pk, source, trajectory.length)
    return trajectory


def _delete_file(name: str | None) -> None:
    if name:
        from django.core.files.storage import default_storage

        default_storage.delete(name)


def trajectory_create_from_upload(
    *,
    project: Project,
    fileobj,
    source: str = Trajectory.Source.UPLOAD,
    policy_name: str = "",
    training_step: int | None = None,
    metadata: dict | None = None,
    user=None,
    accept_warnings: bool = False,
) -> Trajectory:
    """Validate an uploaded .npz against the project's environment and store it.

    States that look physically implausible (annotation.sim.validation.plausibility_warnings:
    joints far outside their limits, a body height the robot never reaches) are refused unless
    accept_warnings; the stored trajectory's ``warnings`` lists what was accepted ([] if nothing).

    Raises:
        ClipwiseError: naming the field and the problem; nothing is stored. Code
            "implausible_states" for warnings that were not accepted.
    """
    if source not in Trajectory.Source.values:
        raise ClipwiseError(
            f"source must be one of {', '.join(Trajectory.Source.values)}, not {source!r}.", field="source"
        )
    max_bytes = upload_max_bytes(project=project)
    payload = _read_limited(fileobj, max_bytes, project=project)
    try:
        arrays = validate_npz(
            io.BytesIO(payload), project.environment, max_bytes=max_bytes, max_steps=settings.CLIPWISE_UPLOAD_MAX_STEPS
        )
    except TrajectoryInvalid as exc:
        raise ClipwiseError(str(exc), field=exc.field, code="invalid_trajectory") from exc
    min_steps = segment_steps(project)
    if arrays.actions.shape[0] < min_steps:
        raise ClipwiseError(
            f"actions: the trajectory has {arrays.actions.shape[0]} steps, but one segment of this project "
            f"needs {min_steps} ({project.segment_seconds} s). Upload a longer trajectory.",
            field="actions",
            code="too_short",
        )
    warnings = plausibility_warnings(project.environment, arrays.qpos)
    if warnings and not accept_warnings:
        raise ClipwiseError(
            "The states look implausible for "
            f"{project.environment}: {'; '.join(warnings)}. Check that qpos is in the model's units and order "
            "(not scaled or shuffled); if the states are right, upload again and accept the warnings "
            "(accept_warnings=true in the API, the checkbox in the admin).",
            field="qpos",
            code="implausible_states",
        )
    trajectory = _store(
        project=project,
        arrays=arrays,
        payload=payload,
        source=source,
        policy_name=policy_name,
        training_step=training_step,
        metadata=metadata,
        user=user,
    )
    trajectory.warnings = warnings
    if warnings:
        logger.info("trajectory %s stored with accepted warnings: %s", trajectory.pk, "; ".join(warnings))
    return trajectory


def _read_limited(fileobj, max_bytes: int, *, project: Project) -> bytes:
    """The upload's bytes, read no further than one byte past the project's limit (refused with 413 over it)."""
    if isinstance(fileobj, (bytes, bytearray)):
        size = len(fileobj)
    elif isinstance(fileobj, (str, Path)):
        size = Path(fileobj).stat().st_size
    else:
        size = getattr(fileobj, "size", None)  # Django's UploadedFile knows its size before it is read
    if isinstance(size, int):
        quota_check_upload_bytes(project=project, size=size)
    if isinstance(fileobj, (bytes, bytearray)):
        data = bytes(fileobj)
    elif isinstance(fileobj, (str, Path)):
        with open(fileobj, "rb") as fh:
            data = fh.read(max_bytes + 1)
    else:
        data = fileobj.read(max_bytes + 1)
    if len(data) > max_bytes:  # a stream whose size was not known beforehand
        quota_check_upload_bytes(project=project, size=len(data), at_least=True)
    if not data:
        raise ClipwiseError("file: the upload is empty.", field="file", code="empty")
    return data


def trajectory_rollout(
    *,
    project: Project,
    policy: str,
    steps: int,
    seed: int,
    policy_path: str | None = None,
    user=None,
) -> Trajectory:
    """Run a policy in the project's environment and store the trajectory it produced."""
    spec = env_spec(project.environment)
    seg_len = segment_steps(project)  # refused before simulating: the locked check in _store is the one that counts
    quota_check_new_segments(project=project, n_segments=steps // seg_len, segment_length=seg_len, field="steps")
    try:
        pol = make_policy(policy, spec, path=policy_path)
    except (ValueError, FileNotFoundError, RuntimeError) as exc:
        raise ClipwiseError(f"policy: {exc}", field="policy") from exc
    rng = np.random.default_rng(seed)
    arrays = rollout(project.environment, pol, steps=steps, rng=rng)
    source = {
        "random": Trajectory.Source.RANDOM,
        "gait": Trajectory.Source.SCRIPTED,
        "torchscript": Trajectory.Source.POLICY,
    }[policy]
    name = Path(policy_path).name if policy_path else policy
    return _store(
        project=project,
        arrays=arrays,
        payload=to_npz_bytes(arrays),
        source=source,
        policy_name=name,
        metadata={"seed": seed, "requested_steps": steps},
        user=user,
        quota_field="steps",
    )
