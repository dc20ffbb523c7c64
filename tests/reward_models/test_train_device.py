"""Which torch device a train worker uses: CUDA where the host has it, by itself; a clear error for a wrong setting."""

import pytest
import torch
from django.test import override_settings

from reward_models.services.execute import train_device


def test_auto_is_cuda_on_a_gpu_host_and_the_cpu_elsewhere():
    assert train_device("auto") == ("cuda" if torch.cuda.is_available() else "cpu")
    with override_settings(CLIPWISE_TRAIN_DEVICE="auto"):
        assert train_device() == ("cuda" if torch.cuda.is_available() else "cpu")
    assert train_device(" CPU ") == "cpu"


@pytest.mark.skipif(torch.cuda.is_available(), reason="this host has CUDA")
def test_asking_for_cuda_on_a_host_without_it_says_what_to_do():
    with override_settings(CLIPWISE_TRAIN_DEVICE="cuda:1"), pytest.raises(RuntimeError) as caught:
        train_device()
    assert "CLIPWISE_TRAIN_DEVICE=cuda:1" in str(caught.value) and "GPU host" in str(caught.value)
