"""A vision reward model: ResNet-18 with a frozen encoder on rendered clip frames, ImageNet-style weights from a local file."""

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from annotation.core.errors import ClipwiseError
from annotation.media.clips import clip_frames
from annotation.media.trajectories import trajectory_rollout
from annotation.models import Clip, Pair
from reward_models.ml.bundle import load_bundle
from reward_models.models import RewardModelRun
from reward_models.services.bundles import bundle_staged
from reward_models.services.runs import run_start

from factories import make_oracle_preferences, make_project, wait_until

pytestmark = [pytest.mark.django_db(transaction=True), pytest.mark.worker, pytest.mark.slow]


@pytest.fixture
def weights(tmp_path) -> Path:
    """An "ImageNet" ResNet-18 state dict on disk (random weights: nothing is downloaded in tests)."""
    import torchvision

    torch.manual_seed(123)
    path = tmp_path / "resnet18-imagenet.pth"
    torch.save(torchvision.models.resnet18(weights=None).state_dict(), path)
    return path


def _finished(run):
    run.refresh_from_db()
    return run.finished


def test_a_frozen_resnet18_trains_on_rendered_frames_and_exports_weights_and_config(celery_worker, weights):
    # Short clips at 10 fps: 1 s segments of 20 steps, 10 frames each; 12 clips rendered by the worker.
    project = make_project(
        name="Vision", fps=10, segment_seconds=1.0, render_width=96, render_height=96,
        selection_strategy="active", random_phase_pairs=10,
    )  # fmt: skip
    for seed in range(2):
        trajectory_rollout(project=project, policy="random", steps=60, seed=seed)
        trajectory_rollout(project=project, policy="gait", steps=60, seed=seed)

    def rendered():
        return Clip.objects.filter(segment__project=project, status=Clip.Status.READY).count() == 12

    wait_until(rendered, timeout=240, what="12 clips rendered")
    make_oracle_preferences(project, 40, seed=2)
    run = run_start(
        project=project, architecture="resnet18", encoder_mode="frozen", pretrained_weights=str(weights),
        ensemble_size=2, hyperparameters={"max_epochs": 15, "patience": 15, "lr": 1e-3, "seed": 0},
    )  # fmt: skip
    wait_until(lambda: _finished(run), timeout=300, what="the vision run to finish")
    assert run.status == RewardModelRun.Status.SUCCEEDED, run.error
    assert run.epoch >= 1 and len(run.history) == run.epoch + run.metrics.get("train/refit_epochs", 0)
    assert run.n_preferences == 40 and 0.0 <= run.metrics["eval/accuracy"] <= 1.0
    assert len(run.traces) == 12 and all(len(t["rewards"]) == 10 for t in run.traces)  # one reward per frame

    with bundle_staged(run) as directory:  # the worker's bundle, copied down from storage
        assert {"model.safetensors", "config.json", "README.md"} <= {p.name for p in directory.iterdir()}
        assert not (directory / "reward.onnx").exists()  # vision bundles: weights and config only
        config = json.loads((directory / "config.json").read_text())
        assert config["input_kind"] == "embeddings" and config["inputs"]["frames_via_encoder"]
        assert config["ensemble_size"] == 2 and config["segment_length"] == 10
        assert config["train_config"]["train"]["model"]["pretrained_path"] == str(weights)
        # The bundle's frozen encoder is the file's ResNet-18 (fc dropped), not a fresh random one.
        tensors = load_file(str(directory / "model.safetensors"))
        given = torch.load(weights, weights_only=True)
        for key in ("conv1.weight", "layer4.1.bn2.running_var", "layer2.0.downsample.0.weight"):
            assert torch.equal(tensors[f"encoder.backbone.{key}"], given[key]), key
        assert not any(k.startswith("encoder.backbone.fc") for k in tensors)
        assert any(k.startswith("members.1.") for k in tensors)
        # It scores frames straight from a clip.
        bundle = load_bundle(directory)
    frames = clip_frames(clip=Clip.objects.filter(segment__project=project).first())
    rewards = bundle.reward_frames(frames)
    assert rewards.shape == (10,) and np.isfinite(rewards).all()
    # The project selects actively: the run's members re-score the queue from the clips' frames.
    wait_until(lambda: RewardModelRun.objects.get(pk=run.pk).rescored_at is not None, timeout=60, what="re-scoring")
    active = Pair.objects.filter(project=project, kind=Pair.Kind.PRODUCTION, priority__gte=1.0)
    assert active.count() > 0 and not active.filter(preference__isnull=False).exists()


@pytest.mark.django_db  # not transactional: nothing reaches a worker (no clip renders, no run starts)
def test_missing_weights_are_refused_before_anything_is_queued():
    project = make_project(name="Vision refusals")
    trajectory_rollout(project=project, policy="random", steps=120, seed=0)
    trajectory_rollout(project=project, policy="gait", steps=120, seed=0)
    make_oracle_preferences(project, 12)
    with pytest.raises(ClipwiseError) as refused:
        run_start(project=project, architecture="resnet18", pretrained_weights="/nowhere/resnet18.pth")
    assert refused.value.field == "pretrained_weights"
    assert "No weights file at /nowhere/resnet18.pth" in refused.value.message
    assert "nothing is downloaded" in refused.value.message
    with pytest.raises(ClipwiseError, match="for the resnet18 architecture only"):
        run_start(project=project, architecture="mlp", pretrained_weights="/nowhere/resnet18.pth")
    # No clip is rendered in this test (no worker): a vision run has nothing to look at yet.
    with pytest.raises(ClipwiseError, match="0 usable preferences .*with both clips rendered"):
        run_start(project=project, architecture="resnet18")
    assert not RewardModelRun.objects.exists()
