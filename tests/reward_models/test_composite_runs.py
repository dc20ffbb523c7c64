"""Runs that start from finished runs, through run_start and the train worker: head-only fine-tuning, training on
from a run (every layer), and composite rewards."""

import numpy as np
import pytest
import torch
from django.test import Client
from safetensors.torch import load_file

from annotation.access.roles import PROJECT_MANAGER
from annotation.core.errors import ClipwiseError
from annotation.media.trajectories import trajectory_rollout
from reward_models.models import RewardModelRun
from reward_models.services.bundles import bundle_load, bundle_staged
from reward_models.services.runs import run_start

from factories import make_oracle_preferences, make_project, make_user, wait_until

pytestmark = [pytest.mark.django_db(transaction=True), pytest.mark.worker, pytest.mark.slow]


def _done(run: RewardModelRun) -> RewardModelRun:
    def finished():
        run.refresh_from_db()
        return run.finished

    wait_until(finished, timeout=300, what=f"run {run.pk} to finish")
    assert run.status == RewardModelRun.Status.SUCCEEDED, run.error
    return run


def _tensors(run: RewardModelRun) -> dict[str, torch.Tensor]:
    with bundle_staged(run) as directory:
        return load_file(str(directory / "model.safetensors"))


def _started(name: str, n_preferences: int) -> tuple:
    """A project of random and gait rollouts with oracle preferences, and a finished two-member run on them."""
    project = make_project(name=name)
    for seed in range(2):
        trajectory_rollout(project=project, policy="random", steps=150, seed=seed)
        trajectory_rollout(project=project, policy="gait", steps=150, seed=seed)
    make_oracle_preferences(project, n_preferences)
    return project, _done(run_start(project=project, ensemble_size=2, hyperparameters={"max_epochs": 12, "seed": 1}))


def test_fine_tune_changes_only_the_heads_and_a_composite_adds_its_frozen_base(celery_worker):
    project, start = _started("Composite", 80)

    # Head-only fine-tune of the start model: a larger lr so that the heads visibly move.
    tuned = _done(run_start(project=project, init_from=start, hyperparameters={"lr": 1e-3, "max_epochs": 5, "seed": 2}))
    assert tuned.max_epochs == 5 and tuned.ensemble_size == 2
    before, after = _tensors(start), _tensors(tuned)
    assert set(before) == set(after)
    heads = [k for k in before if ".head." in k]
    assert heads and all(k.startswith("members.") for k in heads)
    for key in before:
        if key in heads:
            continue
        assert torch.equal(before[key], after[key]), f"{key} changed in a head-only fine-tune"
    assert any(not torch.equal(before[k], after[k]) for k in heads), "no head parameter changed"
    assert tuned.metrics["train/epochs"] >= 1

    # Composite: a new ensemble trains with the start model frozen beside it; its reward is new + base.
    composite = _done(run_start(project=project, base_run=start, ensemble_size=2, hyperparameters={"max_epochs": 8}))
    weights = _tensors(composite)
    base_keys = [k for k in weights if k.startswith("base.")]
    assert base_keys and {k.removeprefix("base.") for k in base_keys} == set(before)
    for key in base_keys:
        assert torch.equal(weights[key], before[key.removeprefix("base.")]), f"{key}: the base changed"
    bundle, base_bundle = bundle_load(composite), bundle_load(start)
    assert bundle.config["composite_base"] is True
    rng = np.random.default_rng(0)
    obs = torch.as_tensor(rng.normal(size=(32, 17)).astype(np.float32))
    act = torch.as_tensor(rng.uniform(-1, 1, size=(32, 6)).astype(np.float32))
    with torch.no_grad():
        total = bundle.model(obs, act)  # (K, B) per member
        new = bundle.model.member_rewards(obs, act)
        base = base_bundle.model.mean_reward(obs, act)
    assert torch.allclose(total, new + base.unsqueeze(0), atol=1e-5)
    # The bundle's reward function (normalized) is that sum too, as is its ONNX export.
    expected = ((new.mean(0) + base).numpy() - bundle.normalization.mean) / bundle.normalization.std
    np.testing.assert_allclose(bundle.reward(obs.numpy(), act.numpy()), expected, rtol=1e-4, atol=1e-4)
    import onnxruntime

    with bundle_staged(composite) as directory:  # bundle_load keeps the weights in memory, not the files
        session = onnxruntime.InferenceSession(str(directory / bundle.config["files"]["onnx"]))
    onnx = session.run(None, {"obs": obs.numpy(), "action": act.numpy()})[0]
    np.testing.assert_allclose(onnx, expected, rtol=1e-3, atol=1e-3)


def test_training_on_from_a_run_trains_every_layer_and_holds_out_only_pairs_labelled_after_it(celery_worker):
    from annotation.models import Preference

    project, start = _started("Continual", 60)
    assert start.metrics["eval/accuracy"] >= 0.75
    # 30 pairs labelled after it, every one against the true return: the start model gets them wrong.
    new = make_oracle_preferences(project, 30, seed=5)
    for pref in Preference.objects.filter(pair__in=new):
        pref.mu_a, pref.outcome = 1.0 - pref.mu_a, "b" if pref.outcome == "a" else "a"
        pref.save(update_fields=["mu_a", "outcome"])

    go_on = _done(run_start(project=project, init_from=start, hyperparameters={"head_only": False, "seed": 2}))
    assert go_on.max_epochs == 20 and go_on.ensemble_size == 2
    assert go_on.metrics["data/val_unseen"] is True and go_on.metrics["data/val_pairs"] == 18
    # Held out only among the new pairs, so the figure tells how the model does on them: badly. Drawn
    # from every pair it would be mostly pairs the start model learnt, and high.
    assert go_on.metrics["eval/accuracy"] < 0.5
    # Worse than chance on them: not usable, however its start model does on them.
    assert start.usable and not go_on.usable and "eval/usable_by_start" not in go_on.metrics
    assert 0 <= go_on.metrics["eval/start_accuracy"] < 0.5
    before, after = _tensors(start), _tensors(go_on)
    changed = {k for k in before if not torch.equal(before[k], after[k])}
    assert any(".head." not in k for k in changed), f"only {sorted(changed)} changed"
    pm = Client()
    pm.force_login(make_user("pm", role=PROJECT_MANAGER))
    page = pm.get(f"/runs/{go_on.pk}/").content.decode()
    assert f"decisive held-out pairs, all labelled after run {start.pk} began" in page
    assert f'every layer trained on from <a href="/runs/{start.pk}/">run {start.pk}</a>' in page

    with pytest.raises(ClipwiseError, match="Choose the run to start from, or leave head_only out"):
        run_start(project=project, hyperparameters={"head_only": False})


@pytest.mark.django_db
def test_starting_points_must_fit():
    project = make_project(name="Mismatch")
    trajectory_rollout(project=project, policy="random", steps=150, seed=0)
    trajectory_rollout(project=project, policy="gait", steps=150, seed=0)
    make_oracle_preferences(project, 12)
    other = make_project(name="Other")
    mlp = RewardModelRun.objects.create(project=project, status="succeeded", bundle_path="bundles/x")
    foreign = RewardModelRun.objects.create(project=other, status="succeeded", bundle_path="bundles/y")
    running = RewardModelRun.objects.create(project=project, status="failed", error="boom")
    with pytest.raises(ClipwiseError, match="A frozen base must have the model of run"):
        run_start(project=project, architecture="resnet18", base_run=mlp)
    with pytest.raises(ClipwiseError, match="Fine-tuning keeps the model of run"):
        run_start(project=project, architecture="resnet18", init_from=mlp)
    for bad in (foreign, running):
        with pytest.raises(ClipwiseError, match="must be a finished run of this project with a bundle"):
            run_start(project=project, base_run=bad)
    assert RewardModelRun.objects.count() == 3
