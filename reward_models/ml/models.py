"""Reward networks: per-step MLP, ResNet-18 vision model, and an ensemble wrapper.

Every reward network maps per-step inputs with arbitrary leading dimensions to one
scalar per step: ``(..., obs_dim) -> (...)``. All of them split into ``features(*inputs)``
and ``head_forward(features)`` (parameters in ``.head``) so that head-only fine-tuning can
precompute the features once and train ``.head`` alone.

- ``MlpReward``: r(obs, action), MLP 256-256-1 with ReLU on concat(obs, action).
- ``VisionReward``: ResNet-18 encoder (fc removed, 512-d) + 2-layer MLP head on uint8 frames.
- ``VisionHead``: the head alone, consuming precomputed embeddings (frozen-encoder mode).
- ``Ensemble``: K members of one architecture, evaluated on one shared batch, plus an
  optional frozen base model whose per-step output is added as a bias (composite reward).

Models describe themselves with ``describe_model`` (a JSON-able dict) and are rebuilt with
``build_from_description``; bundles use this pair.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Literal

import torch
from torch import Tensor, nn

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
EMBED_DIM = 512


@dataclass(frozen=True)
class ModelConfig:
    """Architecture choices for one ensemble member (input sizes come from the data)."""

    architecture: Literal["mlp", "resnet18"] = "mlp"
    """"mlp": r(obs, action) on state; "resnet18": r(frame) on small rendered frames."""
    hidden_sizes: tuple[int, ...] = (256, 256)
    """Hidden layer widths of the MLP trunk (architecture "mlp")."""
    use_action: bool = True
    """Whether the MLP reads the action as well as the observation."""
    normalize_inputs: bool = True
    """MLP: standardize each input dimension with the mean/std over the training segments'
    steps (stored as buffers, so they travel with the weights into bundles and ONNX)."""
    head_hidden: int = 256
    """Hidden width of the vision model's 2-layer MLP head."""
    encoder_mode: Literal["frozen", "finetune"] = "frozen"
    """Vision only: "frozen" trains heads on precomputed embeddings; "finetune" trains the encoder too."""
    pretrained_path: str | None = None
    """Vision only: local .pth file with ImageNet ResNet-18 weights (None: random init)."""

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form (tuples become lists)."""
        d = asdict(self)
        d["hidden_sizes"] = list(self.hidden_sizes)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ModelConfig:
        """Inverse of to_dict; unknown keys are an error."""
        d = dict(d)
        if "hidden_sizes" in d:
            d["hidden_sizes"] = tuple(d["hidden_sizes"])
        return cls(**d)


class MlpReward(nn.Module):
    """Per-step reward r(obs, action) from an MLP on concat(obs, action).

    Shapes: obs (..., obs_dim), action (..., act_dim) -> reward (...). The concatenated input
    is first standardized with the ``input_shift`` / ``input_scale`` buffers (identity until
    ``fit_input_normalization`` sets them; the trainer does so for fresh members).
    """

    def __init__(
        self,
        obs_dim: int,
        act_dim: int = 0,
        *,
        hidden_sizes: Sequence[int] = (256, 256),
        use_action: bool = True,
    ) -> None:
        super().__init__()
        if obs_dim <= 0:
            raise ValueError(f"obs_dim must be positive, got {obs_dim}")
        self.obs_dim = int(obs_dim)
        self.act_dim = int(act_dim)
        self.use_action = bool(use_action and act_dim > 0)
        self.hidden_sizes = tuple(int(h) for h in hidden_sizes)
        layers: list[nn.Module] = []
        width = self.obs_dim + (self.act_dim if self.use_action else 0)
        for h in self.hidden_sizes:
            layers += [nn.Linear(width, h), nn.ReLU()]
            width = h
        self.trunk = nn.Sequential(*layers)
        self.head = nn.Linear(width, 1)
        in_width = self.obs_dim + (self.act_dim if self.use_action else 0)
        self.register_buffer("input_shift", torch.zeros(in_width))
        self.register_buffer("input_scale", torch.ones(in_width))

    @torch.no_grad()
    def fit_input_normalization(self, obs: Tensor, action: Tensor | None = None, *, min_std: float = 1e-6) -> None:
        """Set the input standardization to the per-dimension mean/std of obs (..., obs_dim)
        (and action (..., act_dim)); dimensions with std below min_std are only shifted."""
        x = obs.reshape(-1, self.obs_dim).double()
        if self.use_action:
            assert action is not None, "this MlpReward reads actions"
            x = torch.cat([x, action.reshape(-1, self.act_dim).double()], dim=-1)
        std = x.std(dim=0, unbiased=False)
        self.input_shift.copy_(x.mean(dim=0))
        self.input_scale.copy_(torch.where(std > min_std, std, torch.ones_like(std)))

    def features(self, obs: Tensor, action: Tensor | None = None) -> Tensor:
        """Last hidden layer, shape (..., hidden_sizes[-1])."""
        assert obs.shape[-1] == self.obs_dim, f"obs last dim {obs.shape[-1]} != {self.obs_dim}"
        x = obs.float()
        if self.use_action:
            if action is None:
                raise ValueError("this MlpReward reads actions; pass action (..., act_dim)")
            assert action.shape[-1] == self.act_dim, f"action last dim {action.shape[-1]} != {self.act_dim}"
            assert action.shape[:-1] == obs.shape[:-1], (action.shape, obs.shape)
            x = torch.cat([x, action.float()], dim=-1)
        return self.trunk((x - self.input_shift) / self.input_scale)

    def head_forward(self, features: Tensor) -> Tensor:
        """Reward from features(): (..., hidden) -> (...)."""
        return self.head(features).squeeze(-1)

    def forward(self, obs: Tensor, action: Tensor | None = None) -> Tensor:
        """Per-step reward, shape obs.shape[:-1]."""
        return self.head_forward(self.features(obs, action))


class ResNetEncoder(nn.Module):
    """ResNet-18 trunk (torchvision, fc removed): uint8 frames (..., H, W, 3) -> (..., 512).

    Frames are scaled to [0, 1] and normalized with the ImageNet mean and std.
    """

    def __init__(self) -> None:
        super().__init__()
        import torchvision  # local import: only vision models pay for it

        backbone = torchvision.models.resnet18(weights=None)
        backbone.fc = nn.Identity()
        self.backbone = backbone
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)

    def forward(self, frames: Tensor) -> Tensor:
        """Embeddings of shape frames.shape[:-3] + (512,)."""
        assert frames.dim() >= 4 and frames.shape[-1] == 3, f"want (..., H, W, 3), got {tuple(frames.shape)}"
        lead = frames.shape[:-3]
        x = frames.reshape(-1, *frames.shape[-3:]).permute(0, 3, 1, 2)
        x = x.float() / 255.0 if frames.dtype == torch.uint8 else x.float()
        x = (x - self.mean) / self.std
        return self.backbone(x).reshape(*lead, EMBED_DIM)


class VisionHead(nn.Module):
    """2-layer MLP head on 512-d frame embeddings: (..., 512) -> (...).

    This is the "head-only model that consumes embeddings" of the frozen-encoder mode.
    """

    def __init__(self, embed_dim: int = EMBED_DIM, hidden: int = 256) -> None:
        super().__init__()
        self.embed_dim = int(embed_dim)
        self.hidden = int(hidden)
        self.head = nn.Sequential(nn.Linear(self.embed_dim, self.hidden), nn.ReLU(), nn.Linear(self.hidden, 1))

    def features(self, embeddings: Tensor) -> Tensor:
        """Identity: the embeddings are the features."""
        assert embeddings.shape[-1] == self.embed_dim, (embeddings.shape, self.embed_dim)
        return embeddings.float()

    def head_forward(self, features: Tensor) -> Tensor:
        """Reward from embeddings: (..., 512) -> (...)."""
        return self.head(features).squeeze(-1)

    def forward(self, embeddings: Tensor) -> Tensor:
        """Per-frame reward, shape embeddings.shape[:-1]."""
        return self.head_forward(self.features(embeddings))


class VisionReward(nn.Module):
    """ResNet-18 encoder + 2-layer MLP head on uint8 frames: (..., H, W, 3) -> (...).

    encoder_mode "frozen" turns off the encoder's gradients and keeps it in eval mode
    (train heads on ``precompute_embeddings`` output instead: far cheaper); "finetune"
    trains it too.
    """

    def __init__(self, *, head_hidden: int = 256, encoder_mode: Literal["frozen", "finetune"] = "frozen") -> None:
        super().__init__()
        if encoder_mode not in ("frozen", "finetune"):
            raise ValueError(f"encoder_mode must be 'frozen' or 'finetune', got {encoder_mode!r}")
        self.encoder_mode = encoder_mode
        self.encoder = ResNetEncoder()
        self.head = VisionHead(EMBED_DIM, head_hidden)
        if encoder_mode == "frozen":
            self.encoder.requires_grad_(False)
            self.encoder.eval()

    def train(self, mode: bool = True) -> VisionReward:
        """Like nn.Module.train, but a frozen encoder stays in eval mode (BatchNorm stats fixed)."""
        super().train(mode)
        if self.encoder_mode == "frozen":
            self.encoder.eval()
        return self

    def features(self, frames: Tensor) -> Tensor:
        """Frame embeddings, shape frames.shape[:-3] + (512,)."""
        return self.encoder(frames)

    def head_forward(self, features: Tensor) -> Tensor:
        """Reward from embeddings: (..., 512) -> (...)."""
        return self.head(features)

    def forward(self, frames: Tensor) -> Tensor:
        """Per-frame reward, shape frames.shape[:-3]."""
        return self.head_forward(self.features(frames))


@torch.no_grad()
def precompute_embeddings(encoder: nn.Module, frames: Any, *, batch_size: int = 64) -> Tensor:
    """Embed a frames array once with a (frozen) encoder, in eval mode, in chunks.

    Args:
        encoder: a ResNetEncoder or a VisionReward (its encoder is used).
        frames: uint8 array or tensor (..., H, W, 3), e.g. one clip (L, 96, 96, 3).
        batch_size: frames per forward pass.

    Returns:
        float32 tensor frames.shape[:-3] + (512,) on the CPU.
    """
    if isinstance(encoder, VisionReward):
        encoder = encoder.encoder
    frames_t = torch.as_tensor(frames)
    assert frames_t.dim() >= 4 and frames_t.shape[-1] == 3, tuple(frames_t.shape)
    lead = frames_t.shape[:-3]
    flat = frames_t.reshape(-1, *frames_t.shape[-3:])
    was_training = encoder.training
    encoder.eval()
    device = next(encoder.parameters()).device
    try:
        out = [encoder(flat[i : i + batch_size].to(device)).cpu() for i in range(0, flat.shape[0], batch_size)]
    finally:
        encoder.train(was_training)
    emb = torch.cat(out) if out else torch.zeros(0, EMBED_DIM)
    return emb.reshape(*lead, EMBED_DIM)


def load_pretrained_encoder(model: nn.Module, path: str | Path) -> nn.Module:
    """Load ImageNet ResNet-18 weights from a local .pth state_dict into a vision model.

    Accepts a full torchvision resnet18 state_dict (``fc.*`` keys are ignored), optionally
    wrapped as {"state_dict": ...} and/or with a "module." prefix. Nothing is downloaded.

    Args:
        model: VisionReward, ResNetEncoder, or an Ensemble of VisionReward members (all loaded).
        path: local file written with torch.save(resnet18().state_dict(), path).

    Returns:
        The same model, for chaining.

    Raises:
        FileNotFoundError: the file does not exist.
        ValueError: the file is not a state_dict, or its keys or shapes do not match ResNet-18.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(
            f"pretrained encoder weights not found at {path}; pass the path of a local .pth "
            "file holding a torchvision resnet18 state_dict (nothing is downloaded)"
        )
    state = torch.load(path, map_location="cpu", weights_only=True)
    if isinstance(state, dict) and "state_dict" in state and isinstance(state["state_dict"], dict):
        state = state["state_dict"]
    if not isinstance(state, dict) or not all(isinstance(v, Tensor) for v in state.values()):
        raise ValueError(f"{path} does not hold a state_dict of tensors")
    state = {k.removeprefix("module."): v for k, v in state.items() if not k.removeprefix("module.").startswith("fc.")}

    encoders: list[ResNetEncoder]
    if isinstance(model, ResNetEncoder):
        encoders = [model]
    elif isinstance(model, VisionReward):
        encoders = [model.encoder]
    elif isinstance(model, Ensemble) and all(isinstance(m, VisionReward) for m in model.members):
        encoders = [m.encoder for m in model.members]  # type: ignore[union-attr]
    else:
        raise TypeError(f"cannot load ResNet-18 weights into {type(model).__name__}")

    for enc in encoders:
        expected = enc.backbone.state_dict()
        missing = sorted(set(expected) - set(state))
        unexpected = sorted(set(state) - set(expected))
        bad_shapes = sorted(k for k in set(expected) & set(state) if expected[k].shape != state[k].shape)
        if missing or unexpected or bad_shapes:
            raise ValueError(
                f"{path} is not a torchvision resnet18 state_dict: "
                f"{len(missing)} missing keys {missing[:5]}, {len(unexpected)} unexpected keys "
                f"{unexpected[:5]}, {len(bad_shapes)} shape mismatches {bad_shapes[:5]}"
            )
        enc.backbone.load_state_dict(state, strict=True)
    return model


class Ensemble(nn.Module):
    """K reward members of one architecture, evaluated on one shared batch of inputs.

    ``forward(*inputs)`` returns per-member per-step rewards of shape (K, ...), each member's
    output plus the optional frozen ``base`` model's per-step output (the composite reward
    r_total = r_new + r_base of the shaping report). The base never trains: its parameters
    have requires_grad False and it stays in eval mode.

    strategy "loop" runs the members one after another on the same input tensor;
    "vmap" stacks their parameters and buffers and uses torch.func.vmap (no BatchNorm).
    Both batch the ensemble in the sense that matters (one gather of the unique segments,
    one shared input); on a 2-core CPU the loop measured faster (about 44 ms against 91 ms
    per forward+backward of 3 x 6400 steps through 23-256-256-1), so it is the default.
    """

    def __init__(
        self,
        members: Sequence[nn.Module],
        *,
        base: nn.Module | None = None,
        strategy: Literal["loop", "vmap"] = "loop",
    ) -> None:
        super().__init__()
        if len(members) == 0:
            raise ValueError("an Ensemble needs at least one member")
        kinds = {type(m) for m in members}
        if len(kinds) != 1:
            raise ValueError(f"ensemble members must share one architecture, got {kinds}")
        if strategy not in ("loop", "vmap"):
            raise ValueError(f"strategy must be 'loop' or 'vmap', got {strategy!r}")
        if strategy == "vmap" and any(isinstance(m, nn.modules.batchnorm._BatchNorm) for m in members[0].modules()):
            raise ValueError("strategy 'vmap' needs members without BatchNorm; use 'loop'")
        self.members = nn.ModuleList(members)
        self.strategy = strategy
        self.base = base
        if base is not None:
            base.requires_grad_(False)
            base.eval()
        self._meta: list[nn.Module] = []  # a parameter-free copy for functional_call (not a submodule)

    @property
    def size(self) -> int:
        """Number of members K."""
        return len(self.members)

    def train(self, mode: bool = True) -> Ensemble:
        """Like nn.Module.train, but the frozen base stays in eval mode."""
        super().train(mode)
        if self.base is not None:
            self.base.eval()
        return self

    def member_rewards(self, *inputs: Tensor | None) -> Tensor:
        """Per-member per-step rewards without the base, shape (K, ...)."""
        if self.strategy == "loop":
            return torch.stack([m(*inputs) for m in self.members])
        if not self._meta:
            self._meta.append(copy.deepcopy(self.members[0]).to("meta"))
        per_member = [{**dict(m.named_parameters()), **dict(m.named_buffers())} for m in self.members]
        stacked = {n: torch.stack([p[n] for p in per_member]) for n in per_member[0]}
        meta = self._meta[0]

        def call(tensors: dict[str, Tensor], *args: Tensor | None) -> Tensor:
            return torch.func.functional_call(meta, tensors, args)

        in_dims = (0,) + (None,) * len(inputs)
        return torch.vmap(call, in_dims=in_dims)(stacked, *inputs)

    def base_reward(self, *inputs: Tensor | None) -> Tensor | None:
        """The frozen base model's per-step reward, shape (...), or None without a base."""
        if self.base is None:
            return None
        with torch.no_grad():
            return per_step_reward(self.base, *inputs)

    def forward(self, *inputs: Tensor | None) -> Tensor:
        """Per-member per-step total reward r_new + r_base, shape (K, ...)."""
        r = self.member_rewards(*inputs)
        b = self.base_reward(*inputs)
        return r if b is None else r + b.unsqueeze(0)

    def mean_reward(self, *inputs: Tensor | None) -> Tensor:
        """Ensemble-mean per-step total reward, shape (...)."""
        return self(*inputs).mean(dim=0)


def per_step_reward(model: nn.Module, *inputs: Tensor | None) -> Tensor:
    """Per-step reward of any reward model: an Ensemble's mean, or a single member's output."""
    if isinstance(model, Ensemble):
        return model.mean_reward(*inputs)
    return model(*inputs)


def build_member(config: ModelConfig, *, obs_dim: int = 0, act_dim: int = 0, kind: str = "state") -> nn.Module:
    """Build one fresh ensemble member for a data kind ("state", "embeddings" or "frames").

    Vision members load ``config.pretrained_path`` when it is set.
    """
    if config.architecture == "mlp":
        if kind != "state":
            raise ValueError(f"architecture 'mlp' needs state data (obs/actions), got {kind!r}")
        return MlpReward(obs_dim, act_dim, hidden_sizes=config.hidden_sizes, use_action=config.use_action)
    if config.architecture == "resnet18":
        if kind == "embeddings":
            return VisionHead(EMBED_DIM, config.head_hidden)
        if kind == "frames":
            model = VisionReward(head_hidden=config.head_hidden, encoder_mode=config.encoder_mode)
            if config.pretrained_path:
                load_pretrained_encoder(model, config.pretrained_path)
            return model
        raise ValueError(f"architecture 'resnet18' needs frames or embeddings, got {kind!r}")
    raise ValueError(f"unknown architecture {config.architecture!r}")


def describe_model(model: nn.Module) -> dict[str, Any]:
    """JSON-able description of a reward model's architecture (inverse: build_from_description)."""
    if isinstance(model, Ensemble):
        return {
            "type": "ensemble",
            "size": model.size,
            "member": describe_model(model.members[0]),
            "base": None if model.base is None else describe_model(model.base),
        }
    if isinstance(model, MlpReward):
        return {
            "type": "mlp",
            "obs_dim": model.obs_dim,
            "act_dim": model.act_dim,
            "hidden_sizes": list(model.hidden_sizes),
            "use_action": model.use_action,
        }
    if isinstance(model, VisionHead):
        return {"type": "vision_head", "embed_dim": model.embed_dim, "hidden": model.hidden}
    if isinstance(model, VisionReward):
        return {"type": "vision", "head_hidden": model.head.hidden, "encoder_mode": model.encoder_mode}
    if isinstance(model, ResNetEncoder):
        return {"type": "resnet18_encoder"}
    raise TypeError(f"cannot describe {type(model).__name__}")


def build_from_description(desc: dict[str, Any]) -> nn.Module:
    """Rebuild an (untrained) model from describe_model's output; load weights afterwards."""
    kind = desc["type"]
    if kind == "ensemble":
        members = [build_from_description(desc["member"]) for _ in range(int(desc["size"]))]
        base = None if desc.get("base") is None else build_from_description(desc["base"])
        return Ensemble(members, base=base)
    if kind == "mlp":
        return MlpReward(
            desc["obs_dim"], desc["act_dim"], hidden_sizes=desc["hidden_sizes"], use_action=desc["use_action"]
        )
    if kind == "vision_head":
        return VisionHead(desc["embed_dim"], desc["hidden"])
    if kind == "vision":
        return VisionReward(head_hidden=desc["head_hidden"], encoder_mode=desc["encoder_mode"])
    if kind == "resnet18_encoder":
        return ResNetEncoder()
    raise ValueError(f"unknown model type {kind!r}")


def model_input_kind(model: nn.Module) -> str:
    """Which data kind a reward model reads: "state", "embeddings" or "frames"."""
    if isinstance(model, Ensemble):
        return model_input_kind(model.members[0])
    if isinstance(model, MlpReward):
        return "state"
    if isinstance(model, VisionHead):
        return "embeddings"
    if isinstance(model, VisionReward):
        return "frames"
    raise TypeError(f"unknown reward model {type(model).__name__}")
