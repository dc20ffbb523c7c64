"""Load a downloaded reward-model bundle without the Clipwise server package: ONNX Runtime, or numpy.

    from clipwise_client.bundle import load_bundle
    bundle = load_bundle("bundles/run-12")     # reward.onnx through onnxruntime when installed
    r = bundle.reward(obs, action)             # (B, obs_dim), (B, act_dim) -> (B,) normalised
    bundle.version                             # "run-12": which run made it (config.json)

Two backends give the same rewards as the server's ``reward_models.ml.bundle.load_bundle``:

- ``"onnx"``: ``reward.onnx`` (inputs ``obs`` (B, obs_dim), ``action`` (B, act_dim) float32,
  output ``reward`` (B,), normalisation included); extra ``clipwise-client[onnx]``.
- ``"numpy"``: a numpy forward pass of the state MLP ensemble from ``model.safetensors``
  (``members.K.*`` weights, ``input_shift`` / ``input_scale`` buffers, an optional frozen
  ``base.*`` model) and ``config.json`` (architecture, ``normalization``); extra
  ``clipwise-client[safetensors]``. No torch.

``backend="auto"`` (the default) takes ONNX when the bundle has it and onnxruntime is
installed, else numpy. Vision bundles (ResNet-18 on frames) need torch: the server package's
loader reads them, this one says so.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

BUNDLE_FORMAT = 1
Backend = Literal["auto", "onnx", "numpy"]


class BundleError(ValueError):
    """A bundle this client cannot load or score, with what to do about it."""


@dataclass
class Bundle:
    """A loaded state reward model: ``reward(obs, action)`` and what config.json says about it."""

    directory: Path
    """Where the bundle was loaded from."""
    config: dict[str, Any]
    """The parsed config.json."""
    backend: str
    """"onnx" or "numpy": what computes the rewards."""
    _score: Callable[[np.ndarray, np.ndarray], np.ndarray] = field(repr=False)

    @property
    def version(self) -> str:
        """Which model this is: "run-<id>" for a server run, else its data hash or directory name."""
        return bundle_version(self.config, self.directory)

    @property
    def metrics(self) -> dict[str, Any]:
        """Evaluation figures recorded at export."""
        return self.config.get("metrics") or {}

    @property
    def obs_dim(self) -> int:
        """Observation size the model reads."""
        return int(self.config["inputs"]["obs_dim"])

    @property
    def act_dim(self) -> int:
        """Action size the model was trained with."""
        return int(self.config["inputs"]["act_dim"])

    @property
    def uses_action(self) -> bool:
        """Whether the reward depends on the action."""
        return bool(self.config["inputs"]["uses_action"])

    def reward(self, obs: Any, action: Any = None) -> np.ndarray:
        """Normalised per-step reward r(o_t, a_t) of the ensemble mean.

        Args:
            obs: (obs_dim,) or (..., obs_dim) observations (the one each action was taken in).
            action: matching (..., act_dim) actions; required when the model reads actions.

        Returns:
            float32 array of shape obs.shape[:-1] (a 0-d array for one step).
        """
        o = np.asarray(obs, dtype=np.float32)
        if o.ndim == 0 or o.shape[-1] != self.obs_dim:
            raise ValueError(f"obs last dim {o.shape[-1] if o.ndim else 0} != obs_dim {self.obs_dim} of this bundle")
        lead = o.shape[:-1]
        width = max(self.act_dim, 1)
        if action is None:
            if self.uses_action:
                raise ValueError("this reward model reads actions: pass action")
            a = np.zeros(lead + (width,), np.float32)
        else:
            a = np.asarray(action, dtype=np.float32)
            if a.shape != lead + (self.act_dim,):
                raise ValueError(f"action shape {a.shape} does not match obs {o.shape} (act_dim {self.act_dim})")
            if self.act_dim == 0:
                a = np.zeros(lead + (1,), np.float32)
        r = self._score(o.reshape(-1, self.obs_dim), a.reshape(-1, a.shape[-1]))
        return np.asarray(r, dtype=np.float32).reshape(lead)


def bundle_version(config: dict[str, Any], directory: str | Path | None = None) -> str:
    """The bundle's identity for logs and ``info["reward_bundle"]``: "run-<id>" when a server run made it."""
    train = config.get("train_config") or {}
    run = train.get("run") if isinstance(train, dict) else None
    if run is not None:
        return f"run-{run}"
    if config.get("data_hash"):
        return f"data-{str(config['data_hash'])[:12]}"
    return Path(directory).name if directory is not None else str(config.get("created_at", "unknown"))


def read_config(directory: str | Path) -> dict[str, Any]:
    """Parse a bundle's config.json, checking the format version."""
    path = Path(directory) / "config.json"
    if not path.is_file():
        raise FileNotFoundError(f"no config.json in {directory}: not a reward-model bundle")
    config = json.loads(path.read_text())
    if config.get("format_version") != BUNDLE_FORMAT:
        raise BundleError(
            f"unsupported bundle format {config.get('format_version')!r} (this client reads {BUNDLE_FORMAT}): "
            "upgrade clipwise-client"
        )
    return config


def load_bundle(directory: str | Path, *, backend: Backend = "auto", threads: int = 1) -> Bundle:
    """Load a bundle directory (as unpacked by ``Client.download_bundle``) for scoring state transitions.

    Args:
        directory: the bundle folder (config.json, model.safetensors, reward.onnx, README.md).
        backend: "auto" (ONNX when possible, else numpy), "onnx" or "numpy".
        threads: ONNX Runtime intra-op threads (1 is fastest for the small batches of RL steps).

    Raises:
        FileNotFoundError: no bundle there.
        BundleError: a vision bundle, an unknown format, or a backend the bundle lacks.
        ImportError: the extra the backend needs is not installed (the message names it).
    """
    directory = Path(directory)
    config = read_config(directory)
    kind = config.get("input_kind")
    if kind != "state":
        raise BundleError(
            f"this bundle's model reads {kind} (a ResNet-18 vision model): clipwise_client scores state "
            "models only; load it with the server package's reward_models.ml.bundle.load_bundle (needs torch)"
        )
    onnx_name = (config.get("files") or {}).get("onnx")
    onnx_path = directory / onnx_name if onnx_name else None
    if backend == "auto":
        backend = "onnx" if onnx_path is not None and onnx_path.is_file() and _has("onnxruntime") else "numpy"
        if backend == "numpy" and not (_has("safetensors") and _has("numpy")):
            raise ImportError(
                "scoring a bundle needs ONNX Runtime or safetensors: pip install 'clipwise-client[onnx]' "
                "(or 'clipwise-client[safetensors]' for the numpy forward pass)"
            )
    if backend == "onnx":
        if onnx_path is None or not onnx_path.is_file():
            raise BundleError(f"{directory} has no reward.onnx; use backend='numpy' (clipwise-client[safetensors])")
        return Bundle(directory, config, "onnx", _onnx_scorer(onnx_path, threads))
    if backend == "numpy":
        return Bundle(directory, config, "numpy", _numpy_scorer(directory, config))
    raise ValueError(f"backend must be 'auto', 'onnx' or 'numpy', got {backend!r}")


def _has(module: str) -> bool:
    import importlib.util

    return importlib.util.find_spec(module) is not None


def _onnx_scorer(path: Path, threads: int) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    try:
        import onnxruntime as ort
    except ImportError as exc:
        raise ImportError("the ONNX backend needs onnxruntime: pip install 'clipwise-client[onnx]'") from exc
    options = ort.SessionOptions()
    options.intra_op_num_threads = threads
    options.inter_op_num_threads = 1
    session = ort.InferenceSession(str(path), sess_options=options, providers=["CPUExecutionProvider"])

    def score(obs: np.ndarray, action: np.ndarray) -> np.ndarray:
        return session.run(None, {"obs": obs, "action": action})[0]

    return score


def _numpy_scorer(directory: Path, config: dict[str, Any]) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    try:
        from safetensors.numpy import load_file
    except ImportError as exc:
        raise ImportError(
            "the numpy backend reads model.safetensors: pip install 'clipwise-client[safetensors]'"
        ) from exc
    weights_name = (config.get("files") or {}).get("weights", "model.safetensors")
    tensors = {k: v.astype(np.float32) for k, v in load_file(str(directory / weights_name)).items()}
    forward = _forward(config["architecture"], "", tensors)
    norm = config.get("normalization") or {"mean": 0.0, "std": 1.0}
    mean, std = np.float32(norm["mean"]), np.float32(norm["std"])

    def score(obs: np.ndarray, action: np.ndarray) -> np.ndarray:
        return (forward(obs, action) - mean) / std

    return score


def _forward(
    desc: dict[str, Any], prefix: str, tensors: dict[str, np.ndarray]
) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """Per-step reward (B, obs_dim), (B, act_dim) -> (B,) of a described model (ensemble mean, base added)."""
    kind = desc.get("type")
    if kind == "ensemble":
        members = [_forward(desc["member"], f"{prefix}members.{k}.", tensors) for k in range(int(desc["size"]))]
        base = None if desc.get("base") is None else _forward(desc["base"], f"{prefix}base.", tensors)

        def ensemble(obs: np.ndarray, action: np.ndarray) -> np.ndarray:
            r = np.mean([m(obs, action) for m in members], axis=0)
            return r if base is None else r + base(obs, action)

        return ensemble
    if kind != "mlp":
        raise BundleError(f"the numpy backend computes MLP reward models, not {kind!r}; use the ONNX backend or torch")
    obs_dim, act_dim, use_action = int(desc["obs_dim"]), int(desc["act_dim"]), bool(desc["use_action"])
    layers = [
        (tensors[f"{prefix}trunk.{2 * i}.weight"].T.copy(), tensors[f"{prefix}trunk.{2 * i}.bias"])
        for i in range(len(desc["hidden_sizes"]))
    ]
    head_w, head_b = tensors[f"{prefix}head.weight"].T.copy(), tensors[f"{prefix}head.bias"]
    shift = tensors.get(f"{prefix}input_shift")
    scale = tensors.get(f"{prefix}input_scale")

    def mlp(obs: np.ndarray, action: np.ndarray) -> np.ndarray:
        x = np.concatenate([obs[:, :obs_dim], action[:, :act_dim]], axis=-1) if use_action else obs[:, :obs_dim]
        if shift is not None and scale is not None:
            x = (x - shift) / scale
        for w, b in layers:
            x = np.maximum(x @ w + b, 0.0)
        return (x @ head_w + head_b)[:, 0]

    return mlp
