"""Every way an uploaded trajectory .npz is refused, and what is accepted."""

import io
import os
import pickle
import zipfile

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from annotation.sim.envs import UnknownEnvironment, env_spec  # noqa: E402
from annotation.sim.validation import TrajectoryInvalid, validate_npz  # noqa: E402

ENV = "HalfCheetah-v5"  # nq 9, nv 9, obs 17, act 6
T = 12


def arrays(t=T, **overrides):
    rng = np.random.default_rng(0)
    base = {
        "qpos": rng.normal(size=(t, 9)),
        "qvel": rng.normal(size=(t, 9)),
        "observations": rng.normal(size=(t, 17)).astype(np.float32),
        "actions": rng.uniform(-1, 1, size=(t, 6)).astype(np.float32),
        "rewards": rng.normal(size=t),
    }
    base.update(overrides)
    return {k: v for k, v in base.items() if v is not None}


def npz(compressed=False, **named):
    buf = io.BytesIO()
    (np.savez_compressed if compressed else np.savez)(buf, **named)
    return buf.getvalue()


def refused(payload, env=ENV, **kwargs) -> TrajectoryInvalid:
    with pytest.raises(TrajectoryInvalid) as info:
        validate_npz(payload, env, **kwargs)
    exc = info.value
    assert str(exc) == f"{exc.field}: {exc.problem}"
    assert isinstance(exc, ValueError)
    return exc


# --- accepted -------------------------------------------------------------------------


def test_accepts_a_good_upload_and_normalises_dtypes(tmp_path):
    good = arrays(qpos=np.zeros((T, 9), dtype=np.int32), successes=np.array([0, 1] * (T // 2), dtype=np.int8))
    payload = npz(**good)
    path = tmp_path / "good.npz"
    path.write_bytes(payload)
    for source in (payload, io.BytesIO(payload), str(path), path, bytearray(payload)):
        out = validate_npz(source, ENV)
        assert out.qpos.dtype == np.float64 and out.qpos.shape == (T, 9)
        assert out.observations.dtype == np.float32 and out.actions.dtype == np.float32
        assert out.rewards.dtype == np.float64
        assert out.successes.dtype == np.bool_ and out.successes.tolist() == [False, True] * (T // 2)


def test_accepts_compressed_archives_without_optional_arrays():
    out = validate_npz(npz(compressed=True, **arrays(rewards=None)), ENV)
    assert out.rewards is None and out.successes is None and len(out) == T


def test_accepts_an_env_spec_for_custom_models():
    out = validate_npz(npz(**arrays()), env_spec(ENV))
    assert len(out) == T


# --- the file as a whole --------------------------------------------------------------


def test_refuses_oversize_files():
    exc = refused(npz(**arrays()), max_bytes=1000)
    assert exc.field == "file" and "larger than the limit of 1,000 bytes" in exc.problem


def test_refuses_empty_files():
    exc = refused(b"")
    assert exc.field == "file" and "empty" in exc.problem


@pytest.mark.parametrize("payload", [b"hello, world", b"PK\x03\x04garbage", b"x" * 200])
def test_refuses_files_that_are_not_npz(payload):
    exc = refused(payload)
    assert exc.field == "file" and "not an .npz archive" in exc.problem


def test_refuses_a_bare_npy_array():
    buf = io.BytesIO()
    np.save(buf, np.zeros((T, 9)))
    exc = refused(buf.getvalue())
    assert exc.field == "file" and "single .npy array, not an .npz" in exc.problem


def test_refuses_pickles():
    exc = refused(pickle.dumps(arrays()))
    assert exc.field == "file" and "pickle" in exc.problem


def test_refuses_truncated_archives():
    payload = npz(compressed=True, **arrays(t=500))
    exc = refused(payload[: len(payload) // 2])
    assert exc.field == "file" and "corrupt" in exc.problem


def test_refuses_corrupt_member_data():
    payload = bytearray(npz(compressed=True, **arrays(t=500)))
    # Flip bytes in the middle of the first member's compressed stream.
    start = 30 + len("qpos.npy") + 200
    payload[start : start + 50] = bytes(50)
    exc = refused(bytes(payload))
    assert exc.field == "qpos" and "corrupt" in exc.problem


# --- keys -----------------------------------------------------------------------------


def test_refuses_pickled_object_arrays():
    obj = np.empty((T, 9), dtype=object)
    obj[:] = 1.0
    exc = refused(npz(**arrays(qpos=obj)))
    assert exc.field == "qpos" and "Python objects" in exc.problem


@pytest.mark.parametrize("missing", ["qpos", "qvel", "observations", "actions"])
def test_refuses_missing_required_arrays(missing):
    exc = refused(npz(**arrays(**{missing: None})))
    assert exc.field == missing and "missing required array" in exc.problem


def test_refuses_unknown_arrays_and_names_them():
    exc = refused(npz(**arrays(), images=np.zeros(3), extra=np.zeros(2)))
    assert exc.field in ("images", "extra")
    assert "unexpected array" in exc.problem and "'images'" in exc.problem and "'extra'" in exc.problem
    assert "allowed arrays are qpos, qvel" in exc.problem


def test_refuses_non_npy_members():
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        for key, value in arrays().items():
            member = io.BytesIO()
            np.save(member, value)
            zf.writestr(f"{key}.npy", member.getvalue())
        zf.writestr("notes.txt", "hello")
    exc = refused(buf.getvalue())
    assert exc.field == "notes.txt" and "unexpected array" in exc.problem


# --- shapes and dtypes ----------------------------------------------------------------


def test_shape_message_names_the_env_and_both_shapes():
    exc = refused(npz(**arrays(qpos=np.zeros((120, 8)))))
    assert str(exc) == "qpos: expected 2-D array of shape (T, 9) for HalfCheetah-v5, got (120, 8)"


@pytest.mark.parametrize(
    "field, bad, width",
    [
        ("qpos", np.zeros(T), 9),
        ("qvel", np.zeros((T, 9, 1)), 9),
        ("observations", np.zeros((T, 18)), 17),  # root x included by mistake
        ("actions", np.zeros((T, 5)), 6),
    ],
)
def test_refuses_wrong_ndim_or_width(field, bad, width):
    exc = refused(npz(**arrays(**{field: bad})))
    assert exc.field == field
    assert f"expected 2-D array of shape (T, {width})" in exc.problem and str(bad.shape) in exc.problem


@pytest.mark.parametrize(
    "bad, phrase",
    [
        (np.array([["a"] * 6] * T), "non-numeric dtype <U1"),
        (np.zeros((T, 6), dtype=[("x", "f8")]), "non-numeric dtype structured"),
        (np.zeros((T, 6), dtype=np.complex64), "complex dtype"),
        (np.zeros((T, 6), dtype=bool), "non-numeric dtype bool"),
        (np.zeros((T, 6), dtype="datetime64[s]"), "non-numeric dtype"),
    ],
)
def test_refuses_non_numeric_dtypes(bad, phrase):
    exc = refused(npz(**arrays(actions=bad)))
    assert exc.field == "actions" and phrase in exc.problem


@pytest.mark.skipif(np.dtype(np.longdouble).itemsize <= 8, reason="no extended precision here")
def test_refuses_dtypes_wider_than_64_bits():
    exc = refused(npz(**arrays(qpos=np.zeros((T, 9), dtype=np.longdouble))))
    assert exc.field == "qpos" and "wider than 64 bits" in exc.problem


@pytest.mark.parametrize("field", ["qvel", "observations", "actions", "rewards"])
def test_refuses_mismatched_lengths(field):
    other = arrays(t=T - 1)[field]
    exc = refused(npz(**arrays(**{field: other})))
    assert exc.field == field and f"has {T - 1} steps but qpos has {T}" in exc.problem


def test_refuses_too_short_and_too_long():
    exc = refused(npz(**arrays()), min_steps=20)
    assert exc.field == "qpos" and f"has {T} steps; at least 20" in exc.problem
    exc = refused(npz(**arrays()), max_steps=10)
    assert exc.field == "qpos" and "over the limit of 10" in exc.problem
    exc = refused(npz(**arrays(t=0)))
    assert exc.field == "qpos" and "has 0 steps; at least 1" in exc.problem


def test_refuses_huge_declared_shapes_before_reading_data():
    # Headers claiming 10**12 rows with no data behind them: refused on the header alone.
    buf = io.BytesIO()
    widths = {"qpos": 9, "qvel": 9, "observations": 17, "actions": 6}
    with zipfile.ZipFile(buf, "w") as zf:
        for key, width in widths.items():
            member = io.BytesIO()
            header = {"descr": "<f8", "fortran_order": False, "shape": (10**12, width)}
            np.lib.format.write_array_header_1_0(member, header)
            zf.writestr(f"{key}.npy", member.getvalue())
    exc = refused(buf.getvalue())
    assert exc.field == "qpos" and "over the limit of 100000" in exc.problem


def test_refuses_truncated_array_data():
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        for key, value in arrays().items():
            member = io.BytesIO()
            np.save(member, value)
            raw = member.getvalue()
            zf.writestr(f"{key}.npy", raw[:-8] if key == "actions" else raw)
    exc = refused(buf.getvalue())
    assert exc.field == "actions" and "truncated" in exc.problem


# --- values ---------------------------------------------------------------------------


def test_refuses_nan_and_names_the_index():
    obs = arrays()["observations"].copy()
    obs[3, 2] = np.nan
    exc = refused(npz(**arrays(observations=obs)))
    assert exc.field == "observations" and "non-finite value nan at index (3, 2)" in exc.problem


def test_refuses_inf_in_rewards():
    rewards = np.zeros(T)
    rewards[5] = -np.inf
    exc = refused(npz(**arrays(rewards=rewards)))
    assert exc.field == "rewards" and "non-finite value -inf at index 5" in exc.problem


def test_refuses_values_too_large_for_float32():
    obs = np.zeros((T, 17))
    obs[1, 4] = 1e39
    exc = refused(npz(**arrays(observations=obs)))
    assert exc.field == "observations" and "too large for float32" in exc.problem and "(1, 4)" in exc.problem


def test_refuses_rewards_of_the_wrong_shape_or_dtype():
    exc = refused(npz(**arrays(rewards=np.zeros((T, 1)))))
    assert exc.field == "rewards" and "expected 1-D array of shape (T,)" in exc.problem
    exc = refused(npz(**arrays(rewards=np.array(["x"] * T))))
    assert exc.field == "rewards" and "non-numeric dtype" in exc.problem


def test_refuses_bad_successes():
    exc = refused(npz(**arrays(successes=np.zeros(T, dtype=np.float32))))
    assert exc.field == "successes" and "expected bool" in exc.problem
    exc = refused(npz(**arrays(successes=np.array([0] * 7 + [2] + [1] * (T - 8)))))
    assert exc.field == "successes" and "got 2 at index 7" in exc.problem
    exc = refused(npz(**arrays(successes=np.zeros((T, 2), dtype=bool))))
    assert exc.field == "successes" and "expected 1-D array" in exc.problem
    exc = refused(npz(**arrays(successes=np.zeros(T - 2, dtype=bool))))
    assert exc.field == "successes" and "steps but qpos has" in exc.problem


def test_unknown_environment():
    with pytest.raises(UnknownEnvironment):
        validate_npz(npz(**arrays()), "Humanoid-v5")
