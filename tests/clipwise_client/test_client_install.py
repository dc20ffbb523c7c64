"""The published client installs on its own: a fresh virtual environment, no server package, a real bundle scored."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from bundle_factory import probe_inputs, train_bundle

from reward_models.ml.bundle import load_bundle as server_load_bundle

ROOT = Path(__file__).resolve().parents[2]

SCRIPT = textwrap.dedent(
    """
    import importlib.util, sys
    import numpy as np

    assert importlib.util.find_spec("reward_models") is None, "the server package is importable"
    assert importlib.util.find_spec("torch") is None, "torch came along"
    from clipwise_client.bundle import load_bundle

    probe = np.load(sys.argv[2])
    bundle = load_bundle(sys.argv[1])
    assert bundle.backend == "onnx", bundle.backend
    assert bundle.version == "run-7", bundle.version
    np.testing.assert_allclose(bundle.reward(probe["obs"], probe["act"]), probe["expected"], rtol=0, atol=1e-5)
    try:
        load_bundle(sys.argv[1], backend="numpy")
    except ImportError as exc:
        assert "clipwise-client[safetensors]" in str(exc), exc
    else:
        raise AssertionError("the numpy backend loaded without safetensors installed")

    import gymnasium
    from clipwise_client.gym import LearnedRewardWrapper

    class Box17(gymnasium.Env):
        observation_space = gymnasium.spaces.Box(-1, 1, (17,), np.float32)
        action_space = gymnasium.spaces.Box(-1, 1, (6,), np.float32)

        def reset(self, *, seed=None, options=None):
            super().reset(seed=seed)
            return probe["obs"][0], {}

        def step(self, action):
            return probe["obs"][1], 0.0, False, False, {}

    env = LearnedRewardWrapper(Box17(), sys.argv[1])
    env.reset(seed=0)
    _, reward, _, _, info = env.step(probe["act"][0])
    assert abs(reward - probe["expected"][0]) < 1e-5 and info["reward_bundle"] == "run-7", (reward, info)
    print("client ok")
    """
)


@pytest.mark.slow
def test_the_client_installs_into_a_fresh_venv_and_scores_a_bundle_without_the_server(tmp_path):
    directory, _ = train_bundle(tmp_path / "bundle", run=7)
    obs, act = probe_inputs()
    np.savez(tmp_path / "probe.npz", obs=obs, act=act, expected=server_load_bundle(directory).reward(obs, act))
    (tmp_path / "check.py").write_text(SCRIPT)

    source = tmp_path / "clipwise_client"  # a copy: pip's build leaves build/ and *.egg-info where it builds
    shutil.copytree(
        ROOT / "clipwise_client", source, ignore=shutil.ignore_patterns("build", "*.egg-info", "__pycache__")
    )
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=300)
    python = str(venv / "bin" / "python")
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV", "DJANGO_SETTINGS_MODULE")}
    install = subprocess.run(
        [python, "-m", "pip", "install", "--quiet", f"{source}[onnx,gym]"],
        capture_output=True, text=True, timeout=900, env=env, cwd=tmp_path,
    )  # fmt: skip
    assert install.returncode == 0, install.stdout[-3000:] + install.stderr[-3000:]
    run = subprocess.run(
        [python, str(tmp_path / "check.py"), str(directory), str(tmp_path / "probe.npz")],
        capture_output=True, text=True, timeout=300, env=env, cwd=tmp_path,
    )  # fmt: skip
    assert run.returncode == 0 and "client ok" in run.stdout, run.stdout[-3000:] + run.stderr[-3000:]
