"""An agent whose episodes all end before one segment is told why nothing goes up, and what to change.

Found running bench/closed_loop.py on Hopper-v5: a falling Hopper's first episodes last 20-100
steps, a segment is 188, so ClipwiseUploadCallback uploaded nothing and the loop waited for labels
that could never come, without a word.
"""

import logging

import gymnasium
from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env

from clipwise_client import Client
from clipwise_client.sb3 import ClipwiseUploadCallback


def _run(caplog, min_steps: int = 188, **env_kwargs) -> ClipwiseUploadCallback:
    venv = make_vec_env(lambda: gymnasium.make("Hopper-v5", max_episode_steps=1000, **env_kwargs), n_envs=1, seed=0)
    # Nothing is uploaded in these runs (no stretch reaches min_steps), so the client is never called.
    callback = ClipwiseUploadCallback(Client("http://127.0.0.1:9", "unused"), 1, upload_every=256, min_steps=min_steps)
    with caplog.at_level(logging.WARNING, logger="clipwise_client.sb3"):
        PPO("MlpPolicy", venv, n_steps=256, batch_size=64, n_epochs=1, seed=0, device="cpu").learn(
            512, callback=callback
        )
    return callback


def test_short_episodes_are_counted_and_the_warning_says_what_to_do(caplog):
    callback = _run(caplog)
    assert callback.short_episodes > 5 and callback.uploaded == []
    assert "shorter than one segment (188 steps)" in caplog.text
    assert "terminate_when_unhealthy=False" in caplog.text


def test_without_early_termination_no_episode_is_dropped(caplog):
    """Episodes run their 1,000 steps: none ends short (512 steps stay one running stretch, under min_steps here)."""
    callback = _run(caplog, min_steps=600, terminate_when_unhealthy=False)
    assert callback.short_episodes == 0 and "shorter than one segment" not in caplog.text
