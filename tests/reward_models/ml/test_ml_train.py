"""Training: accuracy on a linear synthetic task, ties, early stopping, base bias, head-only fine-tune."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from reward_models.ml.data import PreferenceData
from reward_models.ml.evaluate import evaluate_model, segment_returns
from reward_models.ml.models import ModelConfig, VisionReward
from reward_models.ml.teachers import equal
from reward_models.ml.train import TrainConfig, ensemble_returns, train_reward_model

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
    member = result.model.members[0]  # the refit standardizes inputs with its training segments' statistics
    used = torch.unique(torch.cat([data.idx_a, data.idx_b]))
    torch.testing.assert_close(
        member.input_shift[:4], data.segments_obs[used].reshape(-1, 4).mean(0), atol=1e-5, rtol=0
    )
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


def test_training_on_from_a_model_trains_every_layer_and_holds_out_only_the_new_pairs(make_linear_data) -> None:
    data = make_linear_data(n_pairs=200, n_segments=100)
    source = train_reward_model(_fast(max_epochs=3), data.subset(np.arange(150))).model
    source_state = {k: v.clone() for k, v in source.state_dict().items()}
    assert TrainConfig.finetune(head_only=False).lr == TrainConfig().lr  # a fresh run's lr, not the head's 1e-5
    cfg = TrainConfig.finetune(head_only=False, model=SMALL, max_epochs=5, patience=100, lr=1e-3)
    new = np.arange(150, data.num_pairs)  # the pairs the source never saw
    result = train_reward_model(cfg, data, init_from=source, val_from=new)
    assert set(result.val_idx) <= set(new) and len(result.val_idx) == round(0.2 * data.num_pairs)
    assert all(torch.equal(source_state[k], v) for k, v in source.state_dict().items())  # source untouched
    changed = {k for k, v in result.model.state_dict().items() if not torch.equal(v, source_state[k])}
    assert any(".head." not in k for k in changed), changed  # not only the head
    assert result.metrics["selection/val/accuracy"] > 0.8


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


def test_the_returned_model_is_trained_on_all_of_2500_pairs(make_linear_data, caplog) -> None:
    data = make_linear_data(n_pairs=2520, n_segments=400)
    assert data.num_pairs >= 2500
    result = train_reward_model(_fast(max_epochs=2, patience=100), data)
    assert result.refit_skipped is None and result.selected is not None
    assert result.refit_history[-1]["refit/pairs"] == data.num_pairs
    np.testing.assert_array_equal(result.trained_idx, np.arange(data.num_pairs))
    assert result.metrics["train/pairs"] == data.num_pairs and result.metrics["train/all_pairs"] is True

    # a limit set by hand still skips the refit, and says so in the result and the log
    with caplog.at_level("WARNING", logger="reward_models.ml.train"):
        limited = train_reward_model(_fast(max_epochs=2, patience=100, refit_max_pairs=2000), data)
    assert limited.selected is None and limited.refit_history == []
    assert "refit_max_pairs=2000" in limited.refit_skipped and f"of the {data.num_pairs} pairs" in limited.refit_skipped
    assert "not trained on every pair" in caplog.text and "refit_max_pairs=2000" in caplog.text
    np.testing.assert_array_equal(limited.trained_idx, limited.train_idx)
    assert limited.metrics["train/all_pairs"] is False and limited.metrics["train/pairs"] == len(limited.train_idx)


def test_result_metrics_describe_the_returned_model(make_linear_data) -> None:
    data = make_linear_data(n_pairs=200, n_segments=100)
    result = train_reward_model(_fast(max_epochs=10, patience=100), data)
    # train/... figures are the returned (refit) model's, on every pair it trained on
    every_pair = evaluate_model(result.model, data)
    assert result.metrics["train/accuracy"] == pytest.approx(every_pair["eval/accuracy"], abs=1e-6)
    assert result.metrics["train/refit"] is True and result.metrics["train/epochs"] == len(result.refit_history)
    # the held-out estimate is the selection pass's, under its own name
    held_out = evaluate_model(result.selected, data, pair_index=result.val_idx)
    assert result.metrics["selection/val/accuracy"] == pytest.approx(held_out["eval/accuracy"], abs=1e-6)
    assert result.metrics["selection/val/accuracy"] == result.best_metrics["val/accuracy"]  # old field kept
    assert [h["epoch"] for h in result.refit_history] == list(range(1, result.metrics["train/epochs"] + 1))
    assert all(np.isfinite(h["train/loss"]) for h in result.refit_history)

    plain = train_reward_model(_fast(max_epochs=3, refit=False), data)
    assert plain.refit_skipped.startswith("refit is off") and plain.metrics["train/refit"] is False


def test_input_standardisation_is_fitted_on_the_training_split_only(make_linear_data) -> None:
    data = make_linear_data(n_pairs=60, n_segments=120)  # many segments in no pair, some only in held-out pairs
    result = train_reward_model(_fast(max_epochs=2, patience=100), data)

    def stats(pair_idx: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        seg = torch.unique(torch.cat([data.idx_a[pair_idx], data.idx_b[pair_idx]]))
        x = torch.cat([data.segments_obs[seg], data.segments_act[seg]], dim=-1).reshape(-1, 6).double()
        return x.mean(0).float(), x.std(0, unbiased=False).float()

    shift, scale = stats(result.train_idx)
    for member in result.selected.members:  # the selection pass never saw the held-out segments
        torch.testing.assert_close(member.input_shift, shift, atol=1e-5, rtol=0)
        torch.testing.assert_close(member.input_scale, scale, atol=1e-5, rtol=0)
    everything = data.segments_obs.reshape(-1, 4).mean(0)
    assert not torch.allclose(result.selected.members[0].input_shift[:4], everything, atol=1e-3)
    refit_shift, _ = stats(np.arange(data.num_pairs))  # the refit trains on every pair: their segments
    torch.testing.assert_close(result.model.members[0].input_shift, refit_shift, atol=1e-5, rtol=0)


def test_observations_one_step_longer_than_actions_are_refused_with_a_hint(make_linear_data) -> None:
    data = make_linear_data(n_pairs=40, n_segments=20)
    obs = torch.cat([data.segments_obs, data.segments_obs[:, -1:]], dim=1)  # the final observation kept
    with pytest.raises(ValueError, match=r"observations has 11 steps per segment, actions 10: trim the observations"):
        PreferenceData(
            idx_a=data.idx_a, idx_b=data.idx_b, mu_a=data.mu_a, segments_obs=obs, segments_act=data.segments_act
        )
    with pytest.raises(ValueError, match=r"observations holds 19 segments, actions 20"):
        PreferenceData(
            idx_a=[0], idx_b=[1], mu_a=[1.0], segments_obs=data.segments_obs[:19], segments_act=data.segments_act
        )
    with pytest.raises(ValueError, match=r"observations must be \(segments, steps, obs_dim\), got shape \(10, 4\)"):
        PreferenceData(idx_a=[0], idx_b=[0], mu_a=[1.0], segments_obs=data.segments_obs[0])
    model = train_reward_model(_fast(max_epochs=1), data).model
    with pytest.raises(ValueError, match="observations has 11 steps per segment, actions 10"):
        ensemble_returns(model, obs.numpy(), data.segments_act.numpy())


def test_ensemble_returns_gives_each_members_return_of_each_segment(make_linear_data) -> None:
    data = make_linear_data(n_pairs=100, n_segments=50)
    result = train_reward_model(_fast(max_epochs=3), data)
    returns = ensemble_returns(result.model, data.segments_obs.numpy(), data.segments_act.numpy(), batch_segments=7)
    assert returns.shape == (3, 50) and returns.dtype == np.float32
    np.testing.assert_allclose(returns, segment_returns(result.model, data.segment_inputs()), rtol=1e-5, atol=1e-4)
    true = data.true_returns.numpy()
    assert np.corrcoef(returns.mean(0), true)[0, 1] > 0.8
