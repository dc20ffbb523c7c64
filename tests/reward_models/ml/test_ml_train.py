"""Training: accuracy on a linear synthetic task, ties, early stopping, base bias, head-only fine-tune."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from reward_models.ml.data import PreferenceData
from reward_models.ml.evaluate import evaluate_model
from reward_models.ml.models import ModelConfig, VisionReward
from reward_models.ml.teachers import equal
from reward_models.ml.train import TrainConfig, train_reward_model

SMALL = ModelConfig(hidden_sizes=(64, 64))


def _fast(**overrides) -> TrainConfig:
    values = {"lr": 1e-3, "max_epochs": 30, "patience": 8, "model": SMALL, "seed": 0}
    values.update(overrides)
    return TrainConfig(**values)


def test_reaches_ninety_percent_on_linear_reward(make_linear_data) -> None:
    data = make_linear_data(n_pairs=400, n_segments=200)
    epochs: list[int] = []
    result = train_reward_model(_fast(), data, on_epoch=lambda e, m: epochs.append(e))
    assert result.best_metrics["val/accuracy"] > 0.9
    assert epochs == [m["epoch"] for m in result.history + result.refit_history] and epochs[0] == 1
    assert {"train/loss", "train/accuracy", "val/accuracy", "val/loss", "time/elapsed_s"} <= set(result.history[0])
    assert result.stopped_reason in {"early_stopping", "max_epochs"}
    assert len(result.val_idx) == round(0.2 * data.num_pairs)
    assert result.model.size == 3 and not result.model.training
    member = result.model.members[0]  # fresh members standardize inputs with the data's statistics
    torch.testing.assert_close(member.input_shift[:4], data.segments_obs.reshape(-1, 4).mean(0), atol=1e-5, rtol=0)
    # held-out pairs over fresh segments, and the predicted returns track the true ones
    held_out = make_linear_data(n_pairs=300, n_segments=150, seed=99)
    metrics = evaluate_model(result.model, held_out)
    assert metrics["eval/accuracy"] > 0.9 and metrics["eval/return_pearson"] > 0.9
    assert metrics["eval/usable"] is True


def test_same_seed_same_run_and_each_unique_segment_once(make_linear_data) -> None:
    data = make_linear_data(n_pairs=60, n_segments=30)
    a = train_reward_model(_fast(max_epochs=2, refit=False), data)
    b = train_reward_model(_fast(max_epochs=2, refit=False), data)
    assert [h["train/loss"] for h in a.history] == [h["train/loss"] for h in b.history]
    # 48 train pairs in one batch of 64 per epoch over at most 30 segments: each computed once
    assert a.counters["train_segment_steps"] <= 2 * 30 * data.segment_length


def test_ties_are_half_targets_and_cant_tell_never_reaches_training(make_linear_data) -> None:
    data = make_linear_data(n_pairs=200, n_segments=100, teacher=equal(1.0))
    assert (data.mu_a == 0.5).sum() > 10
    result = train_reward_model(_fast(max_epochs=3), data)
    assert np.isfinite(result.history[-1]["train/loss"])
    val_mu = data.mu_a[result.val_idx]
    assert result.best_metrics["val/decisive_pairs"] == int((val_mu != 0.5).sum())


def test_early_stopping_restores_best_epoch_and_cancel(make_linear_data) -> None:
    data = make_linear_data(n_pairs=100, n_segments=50)
    stopped = train_reward_model(_fast(max_epochs=200, patience=2, lr=1e-2), data)
    assert stopped.stopped_reason == "early_stopping" and len(stopped.history) < 200
    losses = [h["val/loss"] for h in stopped.history]
    best = int(np.argmin(losses)) + 1  # default: the ensemble's validation loss, one epoch for all
    assert stopped.best_epochs == [best] * 3
    assert len(stopped.history) == best + 2
    assert stopped.best_metrics["val/loss"] == pytest.approx(losses[best - 1], rel=1e-5)

    per_member = train_reward_model(
        _fast(max_epochs=200, patience=3, lr=1e-2, select="member", stop_metric="accuracy"), data
    )
    for member, epoch in enumerate(per_member.best_epochs):
        accs = [h["val/member_accuracy"][member] for h in per_member.history]
        assert accs[epoch - 1] == max(accs)

    calls = iter(range(1000))
    cancelled = train_reward_model(_fast(max_epochs=50), data, should_stop=lambda: next(calls) >= 3)
    assert cancelled.stopped_reason == "cancelled" and len(cancelled.history) <= 3


def test_refit_trains_on_every_pair_for_the_chosen_epochs(make_linear_data) -> None:
    data = make_linear_data(n_pairs=120, n_segments=60)
    refit = train_reward_model(_fast(max_epochs=12, patience=100), data)
    plain = train_reward_model(_fast(max_epochs=12, patience=100, refit=False), data)
    # the selection pass is the same run with or without the refit, and its figures describe it
    assert [h["val/loss"] for h in refit.history] == [h["val/loss"] for h in plain.history]
    assert refit.best_epochs == plain.best_epochs and refit.best_metrics == plain.best_metrics
    for a, b in zip(refit.selected.state_dict().values(), plain.model.state_dict().values(), strict=True):
        assert torch.equal(a, b)
    # the refit ran the chosen number of epochs over all pairs, validation pairs included
    chosen = max(refit.best_epochs)
    assert chosen > 0 and [h["epoch"] for h in refit.refit_history] == list(range(1, chosen + 1))
    assert all(h["phase"] == "refit" and h["refit/pairs"] == data.num_pairs for h in refit.refit_history)
    assert not any("val/loss" in h for h in refit.refit_history)
    # so it fits the pairs the selection model never saw better than that model does
    held = data.subset(refit.val_idx)
    seen = evaluate_model(refit.model, held)["eval/log_loss"]
    unseen = evaluate_model(refit.selected, held)["eval/log_loss"]
    assert seen < unseen
    assert plain.selected is None and plain.refit_history == []

    big = train_reward_model(_fast(max_epochs=2, refit_max_pairs=data.num_pairs - 1), data)  # over the limit
    assert big.selected is None and big.refit_history == []
    calls = iter(range(10_000))  # cancelled in the refit: nothing half-trained is returned as done
    n_steps = 12 * 2 + 3  # 94 training pairs = 2 batches per selection epoch, then 3 refit steps
    cancelled = train_reward_model(_fast(max_epochs=12, patience=100), data, should_stop=lambda: next(calls) >= n_steps)
    assert cancelled.stopped_reason == "cancelled" and len(cancelled.history) == 12 and cancelled.selected is None


def test_epoch_eval_joins_history_and_is_not_timed(make_linear_data) -> None:
    data = make_linear_data(n_pairs=60, n_segments=30)
    seen = []

    def extra(model) -> dict[str, float]:
        seen.append(model.size)
        return {"gold/accuracy": 1.0}

    result = train_reward_model(_fast(max_epochs=2), data, epoch_eval=extra)
    assert seen == [3, 3] and all(h["gold/accuracy"] == 1.0 for h in result.history)
    assert all("time/epoch_eval_s" in h for h in result.history)


def test_base_model_is_a_frozen_additive_bias(make_linear_data) -> None:
    data = make_linear_data(n_pairs=150, n_segments=80)
    base = train_reward_model(_fast(max_epochs=3, ensemble_size=2), data).model
    before = {k: v.clone() for k, v in base.state_dict().items()}
    result = train_reward_model(_fast(max_epochs=3, seed=1), data, base_model=base)
    after = base.state_dict()
    assert all(torch.equal(before[k], after[k]) for k in before)
    assert result.model.base is base
    obs, act = data.segments_obs[:4], data.segments_act[:4]
    with torch.no_grad():
        total = result.model(obs, act)
        new = result.model.member_rewards(obs, act)
        torch.testing.assert_close(total, new + base.mean_reward(obs, act).unsqueeze(0))


def test_head_only_finetune_changes_only_the_head(make_linear_data) -> None:
    data = make_linear_data(n_pairs=150, n_segments=80)
    source = train_reward_model(_fast(max_epochs=2), data).model
    source_state = {k: v.clone() for k, v in source.state_dict().items()}
    cfg = TrainConfig.finetune(model=SMALL, lr=1e-3, max_epochs=3, patience=100)
    assert (TrainConfig.finetune().lr, TrainConfig.finetune().max_epochs) == (1e-5, 20)
    tuned = train_reward_model(cfg, data.subset(np.arange(100)), init_from=source).model
    assert all(torch.equal(source_state[k], v) for k, v in source.state_dict().items())  # source untouched
    changed = {k for k, v in tuned.state_dict().items() if not torch.equal(v, source_state[k])}
    assert changed and all(".head." in k for k in changed), changed
    assert {k for k in source_state if ".head." in k} >= changed


def test_embeddings_data_trains_vision_heads() -> None:
    g = torch.Generator().manual_seed(0)
    emb = torch.randn(40, 4, 512, generator=g)
    true_r = emb[..., 0].sum(-1)
    ia, ib = torch.randint(0, 40, (120,), generator=g), torch.randint(0, 40, (120,), generator=g)
    mu = (true_r[ia] > true_r[ib]).float()
    data = PreferenceData(idx_a=ia, idx_b=ib, mu_a=mu, segments_emb=emb)
    cfg = _fast(max_epochs=5, model=ModelConfig(architecture="resnet18", head_hidden=32))
    result = train_reward_model(cfg, data)
    assert result.model(emb[:2]).shape == (3, 2, 4)
    assert result.history[-1]["train/loss"] < result.history[0]["train/loss"]


@pytest.mark.slow
def test_finetune_vision_trains_the_encoder() -> None:
    g = torch.Generator().manual_seed(0)
    frames = torch.randint(0, 256, (4, 2, 32, 32, 3), dtype=torch.uint8, generator=g)
    data = PreferenceData(
        idx_a=[0, 1, 2, 3, 0], idx_b=[1, 2, 3, 0, 2], mu_a=[1.0, 0.0, 1.0, 0.0, 0.5], segments_frames=frames
    )
    cfg = _fast(
        max_epochs=1,
        ensemble_size=2,
        val_fraction=0.0,
        model=ModelConfig(architecture="resnet18", encoder_mode="finetune", head_hidden=16),
    )
    torch.manual_seed(0)
    result = train_reward_model(cfg, data)
    member = result.model.members[0]
    assert isinstance(member, VisionReward)
    fresh_seed_state = train_reward_model(_fast(max_epochs=0, ensemble_size=2, val_fraction=0.0, model=cfg.model), data)
    w0 = fresh_seed_state.model.members[0].encoder.backbone.conv1.weight
    assert not torch.equal(member.encoder.backbone.conv1.weight, w0)
