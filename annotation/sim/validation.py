"""Strict checking of uploaded trajectory .npz files against an environment's sizes, and a plausibility check.

The archive is inspected member by member: names first, then every array header
(dtype and shape, without reading data), and only then the data, so a hostile file
cannot make the server allocate more than max_steps rows. Pickles are never loaded.

plausibility_warnings then looks at the states themselves: joints far outside the
MuJoCo model's jnt_range, or a body height no robot of that environment reaches (a
cheetah floating above the floor), which usually means scaled or reordered qpos.
They are warnings, not errors: the uploader may accept them.
"""

from __future__ import annotations

import functools
import io
import math
import os
import zipfile
import zlib
from typing import IO

import numpy as np

from annotation.sim.envs import EnvSpec, env_spec, make_env
from annotation.sim.rollout import OPTIONAL_KEYS, REQUIRED_KEYS, TrajectoryArrays

ALLOWED_KEYS: tuple[str, ...] = REQUIRED_KEYS + OPTIONAL_KEYS

UploadSource = bytes | bytearray | memoryview | str | os.PathLike | IO[bytes]

#: Target dtypes of the returned arrays.
_TARGET_DTYPES: dict[str, type] = {
    "qpos": np.float64,
    "qvel": np.float64,
    "observations": np.float32,
    "actions": np.float32,
    "rewards": np.float64,
    "successes": np.bool_,
}


class TrajectoryInvalid(ValueError):
    """An uploaded trajectory was refused; .field names the array (or "file"), .problem says why."""

    def __init__(self, field: str, problem: str) -> None:
        self.field = field
        self.problem = problem
        super().__init__(f"{field}: {problem}")


def validate_npz(
    fileobj_or_bytes: UploadSource,
    env: str | EnvSpec,
    *,
    max_bytes: int = 50_000_000,
    max_steps: int = 100_000,
    min_steps: int = 1,
) -> TrajectoryArrays:
    """Check an uploaded .npz trajectory for env and return its arrays in Clipwise dtypes.

    Required arrays: qpos (T, nq), qvel (T, nv), observations (T, obs_dim), actions
    (T, act_dim); optional: rewards (T,) and successes (T,) bool (or 0/1 integers).
    Numeric arrays may be any integer or float dtype up to 64 bits; they come back as
    float64 (qpos, qvel, rewards) or float32 (observations, actions).

    Args:
        fileobj_or_bytes: the upload as bytes, a path, or a binary file object.
        env: the environment id (or an EnvSpec, e.g. for a custom model).
        max_bytes: largest accepted file size.
        max_steps: most steps T accepted.
        min_steps: fewest steps T accepted.

    Raises:
        TrajectoryInvalid: naming the field and the problem, for the first problem found.
        UnknownEnvironment: env is not a supported id.
    """
    spec = env if isinstance(env, EnvSpec) else env_spec(env)
    payload = _read_payload(fileobj_or_bytes, max_bytes)
    archive = _open_archive(payload)
    with archive:
        members = _members(archive)
        members = {key: members[key] for key in ALLOWED_KEYS if key in members}
        headers = {key: _read_header(archive, info, key) for key, info in members.items()}
        for key, (shape, dtype) in headers.items():
            _check_header(key, shape, dtype, spec)
        steps = headers["qpos"][0][0]
        for key, (shape, _dtype) in headers.items():
            if shape[0] != steps:
                raise TrajectoryInvalid(
                    key, f"has {shape[0]} steps but qpos has {steps}; every array needs one row per step"
                )
        if steps < min_steps:
            raise TrajectoryInvalid("qpos", f"the trajectory has {steps} steps; at least {min_steps} are needed")
        if steps > max_steps:
            raise TrajectoryInvalid("qpos", f"the trajectory has {steps} steps, over the limit of {max_steps}")
        loaded = {key: _read_data(archive, info, key) for key, info in members.items()}
    arrays = {key: _convert(key, value) for key, value in loaded.items()}
    return TrajectoryArrays(
        qpos=arrays["qpos"],
        qvel=arrays["qvel"],
        observations=arrays["observations"],
        actions=arrays["actions"],
        rewards=arrays.get("rewards"),
        successes=arrays.get("successes"),
    )


def _read_payload(source: UploadSource, max_bytes: int) -> bytes:
    if isinstance(source, (bytes, bytearray, memoryview)):
        data = bytes(source)
    elif isinstance(source, (str, os.PathLike)):
        with open(source, "rb") as fh:
            data = fh.read(max_bytes + 1)
    else:
        data = source.read(max_bytes + 1)
        if not isinstance(data, bytes):
            raise TrajectoryInvalid("file", "the upload must be read in binary mode")
    if len(data) > max_bytes:
        raise TrajectoryInvalid("file", f"the file is larger than the limit of {max_bytes:,} bytes")
    if not data:
        raise TrajectoryInvalid("file", "the file is empty")
    return data


def _open_archive(payload: bytes) -> zipfile.ZipFile:
    if payload.startswith(np.lib.format.MAGIC_PREFIX):
        raise TrajectoryInvalid(
            "file", "this is a single .npy array, not an .npz archive; save the arrays with numpy.savez"
        )
    if payload[:1] == b"\x80":
        raise TrajectoryInvalid("file", "this looks like a pickle, not an .npz archive; pickles are not accepted")
    try:
        archive = zipfile.ZipFile(io.BytesIO(payload))
    except (zipfile.BadZipFile, zipfile.LargeZipFile, OSError, ValueError, EOFError) as exc:
        raise TrajectoryInvalid(
            "file", f"not an .npz archive, or a corrupt one ({exc}); save the arrays with numpy.savez"
        ) from exc
    return archive


def _members(archive: zipfile.ZipFile) -> dict[str, zipfile.ZipInfo]:
    members: dict[str, zipfile.ZipInfo] = {}
    unknown: list[str] = []
    for info in archive.infolist():
        name = info.filename
        key = name[:-4] if name.endswith(".npy") else name
        if key not in ALLOWED_KEYS or not name.endswith(".npy"):
            unknown.append(key)
            continue
        if key in members:
            raise TrajectoryInvalid(key, "appears twice in the archive")
        if info.flag_bits & 0x1:
            raise TrajectoryInvalid(key, "is encrypted; upload a plain numpy.savez archive")
        members[key] = info
    if unknown:
        names = ", ".join(repr(k) for k in unknown[:10]) + (" ..." if len(unknown) > 10 else "")
        raise TrajectoryInvalid(
            unknown[0], f"unexpected array(s) {names} in the archive; allowed arrays are {', '.join(ALLOWED_KEYS)}"
        )
    for key in REQUIRED_KEYS:
        if key not in members:
            present = ", ".join(members) or "nothing"
            raise TrajectoryInvalid(key, f"missing required array (the archive holds {present})")
    return members


def _read_header(archive: zipfile.ZipFile, info: zipfile.ZipInfo, key: str) -> tuple[tuple[int, ...], np.dtype]:
    try:
        with archive.open(info) as fh:
            version = np.lib.format.read_magic(fh)
            if version == (1, 0):
                shape, _fortran, dtype = np.lib.format.read_array_header_1_0(fh)
            elif version == (2, 0):
                shape, _fortran, dtype = np.lib.format.read_array_header_2_0(fh)
            else:
                raise TrajectoryInvalid(key, f"unsupported .npy format version {version}; save with numpy.savez")
    except TrajectoryInvalid:
        raise
    except (ValueError, OSError, EOFError, zipfile.BadZipFile, zlib.error, NotImplementedError, RuntimeError) as exc:
        raise TrajectoryInvalid(key, f"corrupt array header ({exc})") from exc
    return tuple(int(n) for n in shape), dtype


def _describe_dtype(dtype: np.dtype) -> str:
    return str(dtype) if dtype.names is None else f"structured dtype {dtype}"


def _check_header(key: str, shape: tuple[int, ...], dtype: np.dtype, spec: EnvSpec) -> None:
    if dtype.hasobject:
        raise TrajectoryInvalid(
            key, "holds Python objects (a pickled object array); only plain numeric arrays are accepted"
        )
    if dtype.names is not None or dtype.subdtype is not None:
        raise TrajectoryInvalid(key, f"non-numeric dtype {_describe_dtype(dtype)}; expected a plain numeric array")
    if key == "successes":
        if dtype.kind not in "biu":
            raise TrajectoryInvalid(key, f"expected bool (or 0/1 integer) values, got dtype {dtype}")
    elif dtype.kind == "c":
        raise TrajectoryInvalid(key, f"complex dtype {dtype} is not accepted; expected real numbers")
    elif dtype.kind not in "iuf":
        raise TrajectoryInvalid(key, f"non-numeric dtype {dtype}; expected float or integer numbers")
    if dtype.itemsize > 8:
        raise TrajectoryInvalid(key, f"dtype {dtype} is wider than 64 bits; use float64 or float32")
    width = {"qpos": spec.nq, "qvel": spec.nv, "observations": spec.obs_dim, "actions": spec.act_dim}.get(key)
    if width is None:
        if len(shape) != 1:
            raise TrajectoryInvalid(key, f"expected 1-D array of shape (T,) for {spec.env_id}, got {shape}")
    elif len(shape) != 2 or shape[1] != width:
        raise TrajectoryInvalid(key, f"expected 2-D array of shape (T, {width}) for {spec.env_id}, got {shape}")


def _read_data(archive: zipfile.ZipFile, info: zipfile.ZipInfo, key: str) -> np.ndarray:
    try:
        with archive.open(info) as fh:
            return np.lib.format.read_array(fh, allow_pickle=False)
    except (ValueError, OSError, EOFError, zipfile.BadZipFile, zlib.error, NotImplementedError, RuntimeError) as exc:
        raise TrajectoryInvalid(key, f"corrupt or truncated array data ({exc})") from exc


def _first_index(mask: np.ndarray) -> tuple[int, ...] | int:
    index = tuple(int(i) for i in np.argwhere(mask)[0])
    return index[0] if len(index) == 1 else index


def _convert(key: str, value: np.ndarray) -> np.ndarray:
    target = _TARGET_DTYPES[key]
    if key == "successes":
        if value.dtype.kind != "b":
            bad = (value != 0) & (value != 1)
            if bad.any():
                index = _first_index(bad)
                raise TrajectoryInvalid(key, f"expected bool or 0/1 values, got {value[index]} at index {index}")
        return np.ascontiguousarray(value, dtype=np.bool_)
    if value.dtype.kind == "f":
        finite = np.isfinite(value)
        if not finite.all():
            index = _first_index(~finite)
            raise TrajectoryInvalid(key, f"non-finite value {value[index]} at index {index}; all values must be finite")
    with np.errstate(over="ignore"):
        converted = np.ascontiguousarray(value, dtype=target)
    if target is np.float32:
        finite = np.isfinite(converted)
        if not finite.all():
            index = _first_index(~finite)
            big = float(value[index])
            limit = float(np.finfo(np.float32).max)
            assert math.isfinite(big)
            raise TrajectoryInvalid(key, f"value {big:g} at index {index} is too large for float32 (limit {limit:.3g})")
    return converted


#: Per environment: (index in qpos of the root height, lowest, highest plausible value). The
#: ranges are wide (real rollouts stay well inside: HalfCheetah's rootz, relative to its start,
#: between -0.35 and 0.15 in 1000 random steps); planar Swimmer and Reacher have no height.
BODY_HEIGHT: dict[str, tuple[int, float, float]] = {
    "HalfCheetah-v5": (1, -0.5, 1.5),
    "Hopper-v5": (1, -0.2, 3.0),
    "Walker2d-v5": (1, -0.2, 3.0),
    "Ant-v5": (2, -0.2, 3.0),
}

#: A limited joint may leave its range by this many range widths (at least JOINT_MIN_SLACK
#: radians or metres) before it is reported: MuJoCo's limits are soft, and Ant's ankles go
#: 0.9 widths past theirs in ordinary random rollouts.
JOINT_SLACK = 1.5
JOINT_MIN_SLACK = 0.3
#: At most this many warnings are listed (the worst joints first).
MAX_WARNINGS = 5


@functools.cache
def _limited_joints(env_id: str) -> tuple[tuple[str, int, float, float], ...]:
    """(name, qpos index, low, high) of the model's limited hinge and slide joints."""
    import mujoco  # already loaded by envs; named here for its constants

    env = make_env(env_id)
    try:
        m = env.unwrapped.model  # type: ignore[attr-defined]
        out = []
        for j in range(m.njnt):
            kinds = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
            if m.jnt_limited[j] and int(m.jnt_type[j]) in kinds:
                name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) or f"joint {j}"
                lo, hi = (float(x) for x in m.jnt_range[j])
                out.append((name, int(m.jnt_qposadr[j]), lo, hi))
        return tuple(out)
    finally:
        env.close()


def plausibility_warnings(env_id: str, qpos: np.ndarray) -> list[str]:
    """What looks physically wrong in a trajectory's states (qpos of shape (T, nq)), worst first; [] if nothing.

    Checks every limited joint against the model's jnt_range (with slack, see JOINT_SLACK)
    and the root height against BODY_HEIGHT.
    """
    qpos = np.asarray(qpos, dtype=np.float64)
    assert qpos.ndim == 2 and qpos.shape[1] == env_spec(env_id).nq, qpos.shape
    steps = qpos.shape[0]
    found: list[tuple[float, str]] = []
    if env_id in BODY_HEIGHT:
        index, low, high = BODY_HEIGHT[env_id]
        z = qpos[:, index]
        bad = int(((z < low) | (z > high)).sum())
        if bad:
            worst = float(z[np.argmax(np.maximum(low - z, z - high))])
            found.append(
                (
                    float(np.max(np.maximum(low - z, z - high))) + 1e6,  # the body height first
                    f"qpos[:, {index}] (the root height) is outside {low:g} to {high:g} on {bad} of {steps} steps "
                    f"(for example {worst:.3g}): the robot would float above the floor or sink through it",
                )
            )
    for name, index, lo, hi in _limited_joints(env_id):
        slack = max(JOINT_MIN_SLACK, JOINT_SLACK * (hi - lo))
        q = qpos[:, index]
        excess = np.maximum(lo - slack - q, q - hi - slack)
        bad = int((excess > 0).sum())
        if bad:
            worst = float(q[np.argmax(excess)])
            found.append(
                (
                    float(excess.max()),
                    f"qpos[:, {index}] (joint {name!r}) is far outside its range {lo:.2f} to {hi:.2f} on {bad} of "
                    f"{steps} steps (for example {worst:.3g})",
                )
            )
    found.sort(key=lambda f: -f[0])
    messages = [m for _, m in found[:MAX_WARNINGS]]
    if len(found) > MAX_WARNINGS:
        messages.append(f"and {len(found) - MAX_WARNINGS} more joints outside their ranges")
    return messages
