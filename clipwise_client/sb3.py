"""Stable-Baselines3 pieces: upload the agent's rollouts for comparison, reward it with a bundle, follow newer bundles.

    from clipwise_client import Client
    from clipwise_client.sb3 import ClipwiseUploadCallback
    model = PPO("MlpPolicy", env)
    model.learn(200_000, callback=ClipwiseUploadCallback(Client(), project_id=3, upload_every=20_000))

Every step it records, per environment, the MuJoCo state the observation was taken in
(``env.unwrapped.data.qpos/qvel``), the observation, the action and the environment's true
reward (``info["true_reward"]`` under LearnedRewardWrapper, else the step's reward). Every
``upload_every`` steps each environment's finished stretch (an episode, or the steps so far
if at least one segment long) goes up as one trajectory .npz, tagged with the training step.
Works with DummyVecEnv (and plain environments SB3 wraps in one); under VecNormalize it records
the original observations (``get_original_obs``), not the normalised ones the policy sees, for
on-policy (PPO, A2C) and off-policy (SAC, TD3) algorithms alike. A finished episode shorter than one segment is not uploaded
(each upload logs how many were dropped): make environments that end episodes when the robot falls
(Hopper, Walker2d, Ant) with ``terminate_when_unhealthy=False``, as Christiano et al. 2017 did.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecEnvWrapper

from clipwise_client.client import Client, ClipwiseApiError, trajectory_npz

logger = logging.getLogger(__name__)


@dataclass
class _Stretch:
    """Steps of one environment since its last upload."""

    qpos: list = field(default_factory=list)
    qvel: list = field(default_factory=list)
    observations: list = field(default_factory=list)
    actions: list = field(default_factory=list)
    rewards: list = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.actions)


def _dummy_envs(venv: VecEnv) -> list:
    while isinstance(venv, VecEnvWrapper):
        venv = venv.venv
    if not isinstance(venv, DummyVecEnv):
        raise TypeError(
            f"ClipwiseUploadCallback reads MuJoCo state from the environments themselves, so it needs a DummyVecEnv, not {type(venv).__name__}"
        )
    return venv.envs


class ClipwiseUploadCallback(BaseCallback):
    """Uploads rollouts every ``upload_every`` steps; upload errors are logged (or raised with raise_on_error).

    Args:
        client: a Client with a write-scope token.
        project_id: the project whose environment the agent runs in.
        upload_every: environment steps (all environments together) between uploads.
        min_steps: shortest stretch uploaded (default: the project's segment length); shorter ones wait.
        policy_name: stored with each trajectory.
        raise_on_error: stop training on a refused upload instead of logging it.
    """

    def __init__(
        self,
        client: Client,
        project_id: int,
        *,
        upload_every: int = 10_000,
        min_steps: int | None = None,
        policy_name: str = "sb3",
        raise_on_error: bool = False,
        verbose: int = 0,
    ) -> None:
        super().__init__(verbose)
        self.client = client
        self.project_id = project_id
        self.upload_every = upload_every
        self.min_steps = min_steps
        self.policy_name = policy_name
        self.raise_on_error = raise_on_error
        self.uploaded: list[dict] = []
        #: Finished episodes dropped for being shorter than min_steps (each flush logs a warning about them).
        self.short_episodes = 0
        self._envs: list = []
        self._state: list[tuple[np.ndarray, np.ndarray]] = []
        self._stretches: list[_Stretch] = []
        self._finished: list[_Stretch] = []
        self._last_upload = 0
        self._normalize = None
        #: Under VecNormalize: the original observation of each environment's current step.
        self._original_obs: np.ndarray | None = None

    def _read_state(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        data = self._envs[i].unwrapped.data
        return data.qpos.copy(), data.qvel.copy()

    def _on_training_start(self) -> None:
        self._envs = _dummy_envs(self.training_env)
        if self.min_steps is None:
            self.min_steps = int(self.client.project(self.project_id)["spec"]["segment_steps"])
        self._state = [self._read_state(i) for i in range(len(self._envs))]
        self._stretches = [_Stretch() for _ in self._envs]
        # SB3 keeps _last_original_obs up to date only in off-policy algorithms (PPO's stays the first
        # reset's), so the callback follows VecNormalize's original observations itself.
        self._normalize = self.model.get_vec_normalize_env()
        self._original_obs = None if self._normalize is None else np.array(self._normalize.get_original_obs())

    def _last_observations(self) -> np.ndarray:
        """The observations the step's actions were chosen on, as the environments made them."""
        if self._normalize is None:
            return np.asarray(self.model._last_obs)  # o_t: SB3 moves it on after the callback
        obs = self._original_obs
        # After step (and any auto-reset) VecNormalize holds the next step's original observations.
        self._original_obs = np.array(self._normalize.get_original_obs())
        return obs

    def _on_step(self) -> bool:
        obs = self._last_observations()
        actions = np.asarray(self.locals.get("clipped_actions", self.locals["actions"]))
        rewards = np.asarray(self.locals["rewards"])
        dones = np.asarray(self.locals["dones"])
        infos = self.locals.get("infos") or [{}] * len(self._envs)
        for i, stretch in enumerate(self._stretches):
            qpos, qvel = self._state[i]
            stretch.qpos.append(qpos)
            stretch.qvel.append(qvel)
            stretch.observations.append(np.asarray(obs[i], dtype=np.float32).reshape(-1))
            stretch.actions.append(np.asarray(actions[i], dtype=np.float32).reshape(-1))
            stretch.rewards.append(float(infos[i].get("true_reward", rewards[i])))
            # After step (and an auto-reset on done) the env holds the state of the next observation.
            self._state[i] = self._read_state(i)
            if dones[i]:
                self._finished.append(stretch)
                self._stretches[i] = _Stretch()
        if self.num_timesteps - self._last_upload >= self.upload_every:
            self._last_upload = self.num_timesteps
            return self.flush()
        return True

    def flush(self) -> bool:
        """Upload what is ready now (finished episodes, and running ones at least one segment long)."""
        ready = [s for s in self._finished if len(s) >= self.min_steps]
        short = len(self._finished) - len(ready)
        self._finished = []
        if short:
            self.short_episodes += short
            logger.warning(
                "%d finished episodes were shorter than one segment (%d steps) and were not uploaded. "
                "An environment that ends episodes early (Hopper, Walker2d, Ant) may never make one that long: "
                "make it with terminate_when_unhealthy=False, as Christiano et al. 2017 did.",
                short, self.min_steps,
            )  # fmt: skip
        for i, stretch in enumerate(self._stretches):
            if len(stretch) >= self.min_steps:
                ready.append(stretch)
                self._stretches[i] = _Stretch()
        for stretch in ready:
            payload = trajectory_npz(
                qpos=np.stack(stretch.qpos),
                qvel=np.stack(stretch.qvel),
                observations=np.stack(stretch.observations),
                actions=np.stack(stretch.actions),
                rewards=np.asarray(stretch.rewards, dtype=np.float64),
            )
            try:
                result = self.client.upload_trajectory(
                    self.project_id,
                    payload,
                    source="policy",
                    policy_name=self.policy_name,
                    training_step=int(self.num_timesteps),
                )
            except ClipwiseApiError as exc:
                if self.raise_on_error:
                    raise
                logger.warning("upload of a %s-step rollout refused: %s", len(stretch), exc)
                continue
            self.uploaded.append(result)
            if self.verbose:
                print(
                    f"clipwise: uploaded trajectory {result['id']} ({len(stretch)} steps, {len(result['segments'])} segments)"
                )
        return True

    def _on_training_end(self) -> None:
        self.flush()


class LearnedRewardVecEnv(VecEnvWrapper):
    """An SB3 VecEnv whose rewards are the bundle's r(o_t, a_t), one model call per step for all environments.

    Each info gains ``true_reward``, ``learned_reward`` and ``reward_bundle`` (the version that
    rewarded the transition). SB3 resets a finished environment inside the same step, so every
    step is a transition and is rewarded. Put it under VecNormalize, not over it: the bundle
    reads the environment's own observations.

    Args:
        venv: the vector environment (DummyVecEnv or SubprocVecEnv).
        bundle: a bundle directory, or an object with ``reward(obs, action) -> array``.
        scale: multiplies the learned reward.
    """

    def __init__(self, venv: VecEnv, bundle, *, scale: float = 1.0) -> None:
        from clipwise_client.gym import RewardSource

        super().__init__(venv)
        self._source = RewardSource(bundle, scale)
        self._obs: np.ndarray | None = None
        self._actions: np.ndarray | None = None

    @property
    def bundle(self):
        """The reward model in use."""
        return self._source.bundle

    def set_bundle(self, bundle) -> None:
        """Swap in a newer reward model; the next step uses it for every environment."""
        self._source.set_bundle(bundle)

    def reset(self):
        """Reset every environment and remember the observations."""
        obs = self.venv.reset()
        self._obs = np.asarray(obs, dtype=np.float32).reshape(self.num_envs, -1)
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        """Remember the actions, then pass them on."""
        self._actions = np.asarray(actions, dtype=np.float32).reshape(self.num_envs, -1)
        self.venv.step_async(actions)

    def step_wait(self):
        """Rewards from the bundle for the observations the actions were taken in."""
        obs, true_rewards, dones, infos = self.venv.step_wait()
        if self._obs is None or self._actions is None:
            raise RuntimeError("call reset() before step()")
        learned = self._source.batch_reward(self._obs, self._actions)
        for i, info in enumerate(infos):
            info["true_reward"] = float(true_rewards[i])
            info["learned_reward"] = float(learned[i])
            info["reward_bundle"] = self._source.version
        self._obs = np.asarray(obs, dtype=np.float32).reshape(self.num_envs, -1)
        return obs, self._source.scale * learned, dones, infos


class BundleFollowerCallback(BaseCallback):
    """Every ``check_every`` steps, asks a BundleFollower for a newer bundle and swaps it into the wrappers.

    Args:
        follower: a clipwise_client.follow.BundleFollower (it also limits API calls to one per every_s).
        wrappers: LearnedRewardVecEnv / LearnedRewardWrapper objects to update.
        check_every: environment steps (all environments together) between checks.
    """

    def __init__(self, follower, *wrappers, check_every: int = 1000, verbose: int = 0) -> None:
        super().__init__(verbose)
        self.follower = follower
        self.wrappers = wrappers
        self.check_every = check_every
        self.switches: list[tuple[int, str | None]] = []
        self._last = 0

    def _on_step(self) -> bool:
        if self.num_timesteps - self._last >= self.check_every:
            self._last = self.num_timesteps
            if self.follower.update(*self.wrappers):
                version = getattr(self.wrappers[0].bundle, "version", None) if self.wrappers else None
                self.switches.append((int(self.num_timesteps), version))
                if self.verbose:
                    print(f"clipwise: reward bundle switched to {version} at step {self.num_timesteps}")
        return True
