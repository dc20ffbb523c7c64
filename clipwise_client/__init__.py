"""Clipwise's Python client: the REST API for ML engineers, a CLI, a Gymnasium wrapper and an SB3 callback.

    from clipwise_client import Client
    client = Client("https://clipwise.example", token="cw_...")   # or CLIPWISE_URL / CLIPWISE_TOKEN
    client.upload_trajectory(3, "rollout.npz")
    client.export_dataset(3, "dataset.zip", agreement="unanimous")

The client uses the standard library only; ``clipwise_client.gym`` needs gymnasium and
numpy, ``clipwise_client.sb3`` needs stable-baselines3.
"""

from clipwise_client.client import Client, ClipwiseApiError, trajectory_npz

__all__ = ["Client", "ClipwiseApiError", "trajectory_npz"]
__version__ = "0.1.0"
