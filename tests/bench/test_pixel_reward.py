"""The pixel-path bench's smoke run: frames rendered, the encoder read from a local weights file, three arms scored."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.slow
def test_pixel_reward_quick_run_with_local_encoder_weights(tmp_path: Path) -> None:
    import torchvision

    torch.manual_seed(3)
    weights = tmp_path / "resnet18.pth"  # stands in for ImageNet weights: nothing is downloaded
    torch.save(torchvision.models.resnet18(weights=None).state_dict(), weights)
    out = tmp_path / "out"
    env = {**os.environ, "MUJOCO_GL": "egl", "PYTHONPATH": str(ROOT)}
    proc = subprocess.run(
        [sys.executable, "bench/pixel_reward.py", "--quick", "--pretrained", str(weights), "--out", str(out)],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert f"weights from {weights}" in proc.stdout
    assert "| head + layer4 fine-tuned | 100 |" in proc.stdout

    results = json.loads((out / "pixel_reward-quick.json").read_text())
    assert results["encoder"] == str(weights)
    arms = {(r["arm"], r["labels"]) for r in results["rows"]}
    assert arms == {
        ("frozen encoder + head", 100),
        ("frozen encoder + head", 200),
        ("head + layer4 fine-tuned", 100),
        ("state MLP", 100),
        ("state MLP", 200),
    }
    for r in results["rows"]:
        assert 0.0 <= r["heldout_accuracy"] <= 1.0 and -1.0 <= r["pearson"] <= 1.0, r
    # the state MLP reads velocities; a single frame of a tracking camera cannot show them
    state = {r["labels"]: r["heldout_accuracy"] for r in results["rows"] if r["arm"] == "state MLP"}
    assert state[200] > 0.75
    assert results["per_frame"]["encoder_gflop"] > 0 and results["per_frame"]["embed_s"] > 0
    # frames and embeddings were cached (the second run of a sitting reads them)
    assert len(list(out.glob("frames-32px-stride25-*.npz"))) == 1
    assert len(list(out.glob("frames-*-emb-pre*.pt"))) == 1
