"""Preference-based reward learning (Christiano et al. 2017) in plain PyTorch and numpy.

Never imports Django or any Clipwise app. Modules, in the order a run uses them:

- ``data``: PreferenceData (unique segments + pair indices), builders, split, bootstrap.
- ``models``: MlpReward, VisionReward / VisionHead (ResNet-18), Ensemble, model specs.
- ``loss``: Bradley-Terry preference probability and cross-entropy with a noise floor.
- ``train``: TrainConfig and train_reward_model (ensemble, early stopping, base bias, head-only).
- ``evaluate``: held-out accuracy, log-loss, calibration, correlations, trace segments.
- ``normalize``: per-step reward normalization constants.
- ``bundle``: save_bundle / load_bundle (safetensors, config.json, reward.onnx, README.md).
- ``active``: ensemble-disagreement scores and de-duplicated query selection.
- ``teachers``: B-Pref scripted teachers for synthetic labels.

Submodules are imported explicitly (``from reward_models.ml.train import ...``) so that
importing the Django app never pulls in torch.
"""
