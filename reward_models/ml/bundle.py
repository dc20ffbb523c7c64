"""Reward-model bundles: one directory an ML engineer downloads and uses without Clipwise.

A bundle holds

- ``model.safetensors``: ensemble weights (``members.K.*``, ``base.*`` for a composite
  model's frozen base, ``encoder.*`` for a frozen vision encoder);
- ``config.json``: architecture, input sizes, segment length, noise parameter,
  normalization constants, label counts, data hash, agreement, metrics, training config;
- ``reward.onnx`` (state models only): per-step reward, inputs ``obs`` (B, obs_dim) and
  ``action`` (B, act_dim) float32, output ``reward`` (B,) = normalized ensemble mean.
  Vision bundles carry weights and config only (ONNX for them is not produced);
- ``README.md``: a model card with the evaluation figures and label agreement.

Usage::

    from reward_models.ml.bundle import load_bundle
    bundle = load_bundle("bundles/run-42")
    r = bundle.reward(obs, action)        # (B, obs_dim), (B, act_dim) -> (B,) normalized
    r0 = bundle.reward(obs[0], action[0]) # (obs_dim,) -> () scalar array
    print(bundle.config["segment_length"], bundle.metrics["val/accuracy"])

Or without torch: ``onnxruntime.InferenceSession("bundles/run-42/reward.onnx")
.run(None, {"obs": obs, "action": action})[0]``.
"""

from __future__ import annotations

import json
import math
import warnings
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors.torch import load_file, save_file
from torch import Tensor, nn

from reward_models.ml.models import (
    Ensemble,
    MlpReward,
    ResNetEncoder,
    build_from_description,
    describe_model,
    model_input_kind,
)
from reward_models.ml.normalize import RewardNormalization
from reward_models.ml.thresholds import USABLE_ACCURACY

BUNDLE_FORMAT = 1
WEIGHTS_FILE = "model.safetensors"
CONFIG_FILE = "config.json"
ONNX_FILE = "reward.onnx"
CARD_FILE = "README.md"
ONNX_OPSET = 17


def _jsonable(value: Any) -> Any:
    """Convert numpy / torch scalars and arrays to JSON types; NaN and inf become None."""
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, (Tensor, np.ndarray)):
        return _jsonable(value.tolist())
    if isinstance(value, (np.bool_, bool)):
        return bool(value)
    if isinstance(value, (np.integer, int)):
        return int(value)
    if isinstance(value, (np.floating, float)):
        f = float(value)
        return f if math.isfinite(f) else None
    if value is None or isinstance(value, str):
        return value
    return str(value)


def _as_ensemble(model: nn.Module) -> Ensemble:
    return model if isinstance(model, Ensemble) else Ensemble([model])


def _all_mlp(model: nn.Module) -> bool:
    """True when every member (and the base, recursively) is an MlpReward: ONNX-exportable."""
    if isinstance(model, Ensemble):
        return all(isinstance(m, MlpReward) for m in model.members) and (model.base is None or _all_mlp(model.base))
    return isinstance(model, MlpReward)


class _NormalizedReward(nn.Module):
    """(obs (B, obs_dim), action (B, act_dim)) -> normalized ensemble-mean reward (B,)."""

    def __init__(self, model: Ensemble, normalization: RewardNormalization, uses_action: bool) -> None:
        super().__init__()
        self.model = model
        self.uses_action = uses_action
        self.register_buffer("mean", torch.tensor(normalization.mean, dtype=torch.float32))
        self.register_buffer("std", torch.tensor(normalization.std, dtype=torch.float32))

    def forward(self, obs: Tensor, action: Tensor) -> Tensor:
        r = self.model.mean_reward(obs, action if self.uses_action else None)
        if not self.uses_action:
            r = r + action[:, :0].sum(dim=-1)  # keeps the documented `action` input in the graph
        return (r - self.mean) / self.std


def export_onnx(
    model: Ensemble, normalization: RewardNormalization, path: str | Path, *, obs_dim: int, act_dim: int
) -> Path:
    """Export the normalized per-step ensemble-mean reward of a state model to ONNX.

    Uses the TorchScript-based exporter (dynamo=False): the dynamo exporter needs the
    onnxscript package, which Clipwise does not install.
    """
    path = Path(path)
    uses_action = bool(getattr(model.members[0], "use_action", False))
    wrapper = _NormalizedReward(model, normalization, uses_action).eval()
    example = (torch.zeros(2, obs_dim), torch.zeros(2, max(act_dim, 1)))  # act_dim 0: a dummy width-1 input
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the legacy exporter's DeprecationWarning
        torch.onnx.export(
            wrapper,
            example,
            str(path),
            input_names=["obs", "action"],
            output_names=["reward"],
            dynamic_axes={"obs": {0: "batch"}, "action": {0: "batch"}, "reward": {0: "batch"}},
            opset_version=ONNX_OPSET,
            dynamo=False,
        )
    return path


def save_bundle(
    directory: str | Path,
    *,
    model: nn.Module,
    normalization: RewardNormalization,
    config: dict[str, Any] | None = None,
    metrics: dict[str, Any] | None = None,
    label_counts: dict[str, int] | None = None,
    data_hash: str | None = None,
    agreement: dict[str, Any] | float | None = None,
    segment_length: int | None = None,
    noise: float = 0.1,
    encoder: ResNetEncoder | None = None,
    history: list[dict[str, Any]] | None = None,
    name: str = "Clipwise reward model",
    extra: dict[str, Any] | None = None,
) -> Path:
    """Write a reward-model bundle (see the module docstring) into directory.

    Args:
        directory: created if missing; existing bundle files are overwritten.
        model: the trained Ensemble (TrainResult.model) or a single member.
        normalization: constants from compute_normalization, applied by reward()/ONNX.
        config: the training configuration (TrainConfig.to_dict()) and anything else to record.
        metrics: evaluation figures (val/..., eval/... keys).
        label_counts: data.label_counts(...) of the training data.
        data_hash: data.data_hash(...) of the training data.
        agreement: label agreement, e.g. {"krippendorff_alpha": 0.78, "unanimous_fraction": 0.6}.
        segment_length: steps per training segment.
        noise: the preference model's random-answer probability used in training.
        encoder: the frozen ResNetEncoder of an embeddings model, so the bundle can score frames.
        history: per-epoch training metrics (kept in config.json).
        name: title of the model card.
        extra: more JSON-able fields for config.json.

    Returns:
        The bundle directory.
    """
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    ensemble = _as_ensemble(model).cpu().eval()
    kind = model_input_kind(ensemble)
    member = ensemble.members[0]

    tensors = {k: v.detach().cpu().contiguous().clone() for k, v in ensemble.state_dict().items()}
    if encoder is not None:
        tensors.update({f"encoder.{k}": v.detach().cpu().contiguous().clone() for k, v in encoder.state_dict().items()})
    save_file(
        tensors, str(directory / WEIGHTS_FILE), metadata={"format": "clipwise-reward", "version": str(BUNDLE_FORMAT)}
    )

    inputs: dict[str, Any]
    if kind == "state":
        assert isinstance(member, MlpReward)
        inputs = {"obs_dim": member.obs_dim, "act_dim": member.act_dim, "uses_action": member.use_action}
    elif kind == "embeddings":
        inputs = {"embed_dim": getattr(member, "embed_dim", 512), "frames_via_encoder": encoder is not None}
    else:
        inputs = {"frames": "uint8 (..., H, W, 3), e.g. 96x96"}

    onnx_file = None
    if kind == "state" and _all_mlp(ensemble):
        export_onnx(
            ensemble, normalization, directory / ONNX_FILE, obs_dim=inputs["obs_dim"], act_dim=inputs["act_dim"]
        )
        onnx_file = ONNX_FILE

    metrics = dict(metrics or {})
    cfg: dict[str, Any] = {
        "format_version": BUNDLE_FORMAT,
        "name": name,
        "created_at": datetime.now(UTC).isoformat(timespec="seconds"),
        "architecture": describe_model(ensemble),
        "encoder": None if encoder is None else describe_model(encoder),
        "input_kind": kind,
        "inputs": inputs,
        "ensemble_size": ensemble.size,
        "composite_base": ensemble.base is not None,
        "segment_length": segment_length,
        "noise": noise,
        "normalization": normalization.to_dict(),
        "label_counts": label_counts,
        "data_hash": data_hash,
        "agreement": agreement,
        "metrics": metrics,
        "train_config": config,
        "history": history,
        "files": {"weights": WEIGHTS_FILE, "onnx": onnx_file, "card": CARD_FILE},
    }
    if extra:
        cfg.update(extra)
    cfg = _jsonable(cfg)
    (directory / CONFIG_FILE).write_text(json.dumps(cfg, indent=2, sort_keys=False) + "\n")
    (directory / CARD_FILE).write_text(_model_card(cfg))
    return directory


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    if value is None:
        return "n/a"
    return str(value)


def _model_card(cfg: dict[str, Any]) -> str:
    """Markdown model card from the bundle config."""
    metrics = cfg.get("metrics") or {}
    acc = metrics.get("val/accuracy", metrics.get("eval/accuracy"))
    usable = acc is not None and acc > USABLE_ACCURACY
    lines = [
        f"# {cfg['name']}",
        "",
        "A reward model learned from pairwise human preferences over short robot clips",
        "(Bradley-Terry model, Christiano et al. 2017), exported by Clipwise.",
        "",
        "## Model",
        "",
        f"- Input kind: {cfg['input_kind']}; inputs: {json.dumps(cfg['inputs'])}",
        f"- Architecture: {json.dumps(cfg['architecture']['member'])}",
        f"- Ensemble members: {cfg['ensemble_size']} (output is the ensemble mean)",
        f"- Composite reward (frozen base model added as a bias): {'yes' if cfg['composite_base'] else 'no'}",
        f"- Segment length: {_fmt(cfg['segment_length'])} steps; preference noise: {_fmt(cfg['noise'])}",
        f"- Normalization: (r - {_fmt(cfg['normalization']['mean'])}) / {_fmt(cfg['normalization']['std'])}"
        f" over {cfg['normalization']['reference_steps']} reference steps",
        f"- Files: {', '.join(f for f in cfg['files'].values() if f)}",
        "",
        "## Training data",
        "",
        f"- Label counts: {json.dumps(cfg['label_counts'])}",
        f"- Data hash (sha256): `{_fmt(cfg['data_hash'])}`",
        f"- Label agreement: {json.dumps(cfg['agreement'])}",
        "",
        "## Evaluation",
        "",
        f"Usable (held-out accuracy on decisive pairs > {USABLE_ACCURACY}): **{'yes' if usable else 'no'}**",
        "",
    ]
    if metrics.get("train/refit_epochs"):
        lines += [
            "The held-out figures are those of the validation pass, trained on the other pairs. The exported",
            f"model was then trained again on all {_fmt(metrics.get('train/refit_pairs'))} pairs, the held-out ones"
            f" included, for the {_fmt(metrics['train/refit_epochs'])} epochs that pass chose.",
            "",
        ]
    lines += [
        "| metric | value |",
        "|---|---|",
    ]
    for key, value in metrics.items():
        if not isinstance(value, list):
            lines.append(f"| {key} | {_fmt(value)} |")
    lines += [
        "",
        "## Usage",
        "",
        "```python",
        "from reward_models.ml.bundle import load_bundle",
        "bundle = load_bundle('path/to/bundle')",
        "r = bundle.reward(obs, action)  # (B, obs_dim), (B, act_dim) -> (B,) normalized reward",
        "```",
        "",
    ]
    if cfg["files"].get("onnx"):
        lines += [
            "Without torch: `onnxruntime.InferenceSession('reward.onnx').run(None, {'obs': obs, 'action': action})[0]`",
            "(float32 inputs, same normalized output).",
            "",
        ]
    lines += [
        "## Limitations",
        "",
        "- The reward is only meaningful on states like those in the labeled clips; re-label",
        "  when the policy's behaviour moves away from them.",
        "- Only reward differences are identified; the offset and scale come from normalization.",
        "",
    ]
    return "\n".join(lines)


@dataclass
class RewardBundle:
    """A loaded bundle: the model, its config, and numpy-in / numpy-out reward functions."""

    directory: Path
    """Where the bundle was loaded from."""
    config: dict[str, Any]
    """The parsed config.json."""
    model: Ensemble
    """The ensemble (eval mode, CPU)."""
    normalization: RewardNormalization
    """Constants applied by the reward functions."""
    encoder: ResNetEncoder | None = None
    """Frozen vision encoder of an embeddings model, when the bundle carries one."""

    @property
    def metrics(self) -> dict[str, Any]:
        """Evaluation figures recorded at export."""
        return self.config.get("metrics") or {}

    @property
    def onnx_path(self) -> Path | None:
        """Path of reward.onnx, or None for bundles without it."""
        name = self.config["files"].get("onnx")
        return None if name is None else self.directory / name

    @torch.no_grad()
    def reward(self, obs: Any, action: Any = None) -> np.ndarray:
        """Normalized per-step reward of a state model.

        Args:
            obs: (obs_dim,) or (B, obs_dim) (any leading dims) observations.
            action: matching (act_dim,) / (B, act_dim) actions; required when the model uses actions.

        Returns:
            float32 array of shape obs.shape[:-1] (a 0-d array for a single step).
        """
        if self.config["input_kind"] != "state":
            raise TypeError(f"this bundle reads {self.config['input_kind']}; use reward_frames / reward_embeddings")
        inputs = self.config["inputs"]
        o = torch.as_tensor(np.asarray(obs, dtype=np.float32))
        if o.shape[-1] != inputs["obs_dim"]:
            raise ValueError(f"obs last dim {o.shape[-1]} != obs_dim {inputs['obs_dim']}")
        a = None
        if inputs["uses_action"]:
            if action is None:
                raise ValueError("this reward model reads actions: pass action")
            a = torch.as_tensor(np.asarray(action, dtype=np.float32))
            if a.shape != o.shape[:-1] + (inputs["act_dim"],):
                raise ValueError(f"action shape {tuple(a.shape)} does not match obs {tuple(o.shape)}")
        return self.normalization.apply(self.model.mean_reward(o, a)).numpy().astype(np.float32)

    @torch.no_grad()
    def reward_embeddings(self, embeddings: Any) -> np.ndarray:
        """Normalized per-frame reward from (..., 512) embeddings (embeddings models)."""
        if self.config["input_kind"] != "embeddings":
            raise TypeError(f"this bundle reads {self.config['input_kind']}")
        e = torch.as_tensor(np.asarray(embeddings, dtype=np.float32))
        return self.normalization.apply(self.model.mean_reward(e)).numpy().astype(np.float32)

    @torch.no_grad()
    def reward_frames(self, frames: Any) -> np.ndarray:
        """Normalized per-frame reward from uint8 (..., H, W, 3) frames (vision models)."""
        f = torch.as_tensor(np.asarray(frames, dtype=np.uint8))
        if self.config["input_kind"] == "frames":
            return self.normalization.apply(self.model.mean_reward(f)).numpy().astype(np.float32)
        if self.config["input_kind"] == "embeddings" and self.encoder is not None:
            return self.reward_embeddings(self.encoder(f).numpy())
        raise TypeError("this bundle cannot score frames (no vision encoder in it)")


def load_bundle(directory: str | Path) -> RewardBundle:
    """Load a bundle written by save_bundle (weights on CPU, eval mode).

    Raises:
        FileNotFoundError: directory or one of its files is missing.
        ValueError: unknown bundle format version.
    """
    directory = Path(directory)
    cfg_path = directory / CONFIG_FILE
    if not cfg_path.is_file():
        raise FileNotFoundError(f"no {CONFIG_FILE} in {directory}: not a reward-model bundle")
    cfg = json.loads(cfg_path.read_text())
    if cfg.get("format_version") != BUNDLE_FORMAT:
        raise ValueError(f"unsupported bundle format {cfg.get('format_version')!r} (this code reads {BUNDLE_FORMAT})")
    tensors = load_file(str(directory / cfg["files"]["weights"]))
    model = build_from_description(cfg["architecture"])
    assert isinstance(model, Ensemble)
    model.load_state_dict({k: v for k, v in tensors.items() if not k.startswith("encoder.")}, strict=True)
    model.eval()
    encoder = None
    if cfg.get("encoder") is not None:
        encoder = build_from_description(cfg["encoder"])
        assert isinstance(encoder, ResNetEncoder)
        encoder.load_state_dict({k.removeprefix("encoder."): v for k, v in tensors.items() if k.startswith("encoder.")})
        encoder.eval()
    return RewardBundle(
        directory=directory,
        config=cfg,
        model=model,
        normalization=RewardNormalization.from_dict(cfg["normalization"]),
        encoder=encoder,
    )
