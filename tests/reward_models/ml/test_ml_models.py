"""Reward networks: MLP shapes, ensemble strategies and base bias, ResNet-18 vision model."""

from __future__ import annotations

import pytest
import torch

from reward_models.ml.models import (
    Ensemble,
    MlpReward,
    ResNetEncoder,
    VisionHead,
    VisionReward,
    build_from_description,
    describe_model,
    load_pretrained_encoder,
    precompute_embeddings,
)


def test_mlp_per_step_reward_shapes() -> None:
    m = MlpReward(5, 2)
    assert m(torch.zeros(3, 7, 5), torch.zeros(3, 7, 2)).shape == (3, 7)
    assert m(torch.zeros(5), torch.zeros(2)).shape == ()
    assert [layer.out_features for layer in m.trunk if isinstance(layer, torch.nn.Linear)] == [256, 256]
    with pytest.raises(ValueError, match="action"):
        m(torch.zeros(3, 5))
    with pytest.raises(AssertionError):
        m(torch.zeros(3, 4), torch.zeros(3, 2))
    obs_only = MlpReward(5, 2, use_action=False)
    assert obs_only(torch.zeros(4, 5)).shape == (4,)


def test_mlp_input_normalization_standardizes_inputs() -> None:
    m = MlpReward(3, 1, hidden_sizes=(4,))
    obs, act = torch.randn(50, 3) * torch.tensor([10.0, 0.1, 1.0]) + 5, torch.randn(50, 1)
    obs[:, 2] = 7.0  # a constant dimension is only shifted
    m.fit_input_normalization(obs, act)
    x = (torch.cat([obs, act], -1) - m.input_shift) / m.input_scale
    torch.testing.assert_close(x.mean(0), torch.zeros(4), atol=1e-5, rtol=0)
    torch.testing.assert_close(x.std(0, unbiased=False)[[0, 1, 3]], torch.ones(3), atol=1e-4, rtol=0)
    assert m.input_scale[2] == 1.0
    assert {"input_shift", "input_scale"} <= set(m.state_dict())


def test_ensemble_loop_and_vmap_agree_including_gradients() -> None:
    torch.manual_seed(0)
    members = [MlpReward(4, 2, hidden_sizes=(16, 16)) for _ in range(3)]
    for i, m in enumerate(members):  # buffers differ per member too
        m.fit_input_normalization(torch.randn(20, 4) * (i + 1), torch.randn(20, 2) + i)
    loop = Ensemble(members)
    vmap = Ensemble(members, strategy="vmap")
    obs, act = torch.randn(6, 5, 4), torch.randn(6, 5, 2)
    r_loop, r_vmap = loop(obs, act), vmap(obs, act)
    assert r_loop.shape == (3, 6, 5)
    torch.testing.assert_close(r_loop, r_vmap)
    r_vmap.sum().backward()
    g_vmap = [p.grad.clone() for p in members[1].parameters()]
    for p in loop.parameters():
        p.grad = None
    loop(obs, act).sum().backward()
    for g, p in zip(g_vmap, members[1].parameters(), strict=True):
        torch.testing.assert_close(g, p.grad)


def test_ensemble_base_adds_frozen_bias() -> None:
    torch.manual_seed(0)
    base = MlpReward(4, 2, hidden_sizes=(8,))
    ens = Ensemble([MlpReward(4, 2, hidden_sizes=(8,)) for _ in range(2)], base=base)
    obs, act = torch.randn(3, 4), torch.randn(3, 2)
    expected = ens.member_rewards(obs, act) + base(obs, act).unsqueeze(0)
    torch.testing.assert_close(ens(obs, act), expected)
    assert not any(p.requires_grad for p in base.parameters())
    ens.train()
    assert not base.training


def test_describe_and_rebuild_round_trip() -> None:
    ens = Ensemble([MlpReward(4, 2, hidden_sizes=(8, 8)) for _ in range(2)], base=Ensemble([MlpReward(4, 2)]))
    rebuilt = build_from_description(describe_model(ens))
    assert describe_model(rebuilt) == describe_model(ens)
    rebuilt.load_state_dict(ens.state_dict())
    obs, act = torch.randn(3, 4), torch.randn(3, 2)
    torch.testing.assert_close(rebuilt(obs, act), ens(obs, act))


def test_vision_reward_forward_and_frozen_embeddings_path() -> None:
    torch.manual_seed(0)
    model = VisionReward(encoder_mode="frozen").eval()
    frames = torch.randint(0, 256, (2, 3, 96, 96, 3), dtype=torch.uint8)  # 2 segments x 3 frames
    with torch.no_grad():
        r = model(frames)
    assert r.shape == (2, 3)
    emb = precompute_embeddings(model, frames, batch_size=4)
    assert emb.shape == (2, 3, 512) and emb.dtype == torch.float32
    with torch.no_grad():
        torch.testing.assert_close(model.head(emb), r, rtol=1e-4, atol=1e-5)
    assert not any(p.requires_grad for p in model.encoder.parameters())
    assert all(p.requires_grad for p in model.head.parameters())
    model.train()
    assert not model.encoder.training  # frozen BatchNorm statistics stay fixed
    head = VisionHead()
    assert head(emb).shape == (2, 3)


def test_load_pretrained_encoder_from_local_state_dict(tmp_path) -> None:
    import torchvision

    torch.manual_seed(1)
    reference = torchvision.models.resnet18(weights=None)  # full state_dict, fc included
    path = tmp_path / "resnet18.pth"
    torch.save(reference.state_dict(), path)
    model = VisionReward()
    load_pretrained_encoder(model, path)
    torch.testing.assert_close(model.encoder.backbone.conv1.weight, reference.conv1.weight)
    torch.testing.assert_close(model.encoder.backbone.layer4[1].bn2.running_var, reference.layer4[1].bn2.running_var)

    with pytest.raises(FileNotFoundError, match="nothing is downloaded"):
        load_pretrained_encoder(model, tmp_path / "missing.pth")
    state = reference.state_dict()
    del state["layer1.0.conv1.weight"]
    state["extra.weight"] = torch.zeros(1)
    bad = tmp_path / "bad.pth"
    torch.save(state, bad)
    with pytest.raises(ValueError, match="1 missing keys.*layer1.0.conv1.weight.*1 unexpected"):
        load_pretrained_encoder(ResNetEncoder(), bad)
