"""Clipwise's Python client: the REST API for ML engineers, a CLI, a Gymnasium wrapper and an SB3 callback.

    from clipwise_client import Client
    client = Client("https://clipwise.example", token="cw_...")   # or CLIPWISE_URL / CLIPWISE_TOKEN
    client.upload_trajectory(3, "rollout.npz")
    client.export_dataset(3, "dataset.zip", agreement="unanimous")

The client uses the standard library only. ``clipwise_client.bundle`` loads reward-model
bundles (extra ``onnx`` or ``safetensors``), ``clipwise_client.gym`` wraps Gymnasium
environments (extra ``gym``), ``clipwise_client.sb3`` Stable-Baselines3 (extra ``sb3``), and
``clipwise_client.follow.BundleFollower`` switches to a project's newest usable bundle.
"""

from clipwise_client.client import Client, ClipwiseApiError, trajectory_npz

__all__ = ["Client", "ClipwiseApiError", "trajectory_npz"]
__version__ = "0.2.0"
