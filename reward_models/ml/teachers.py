"""Scripted teachers (B-Pref) that answer pair queries from true per-step rewards.

Lee, Smith, Dragan, Abbeel, "B-Pref: Benchmarking Preference-Based Reinforcement Learning",
NeurIPS 2021 Datasets and Benchmarks (code: github.com/rll-research/BPref,
``reward_model.py: RewardModel.get_label``). A B-Pref teacher is a stochastic preference
model with five knobs, applied in this order:

1. skip: if max(R_A, R_B) <= skip_threshold (undiscounted returns) the query is skipped
   (here: "cant_tell");
2. equal: if |R_A - R_B| < equal_threshold (undiscounted) the answer is "equal"
   (applied last, so it overrides a mistake);
3. myopic: returns for the choice are sum_t gamma^(L-1-t) r_t, weighting later steps more;
4. rationality: beta = inf picks the larger (discounted) return; finite beta samples
   P(A) = exp(beta R_A) / (exp(beta R_A) + exp(beta R_B)) (Bradley-Terry / Boltzmann,
   beta is an inverse temperature: larger is more rational);
5. mistake: the answer is flipped with probability eps_mistake.

B-Pref's named teachers: oracle, mistake (eps 0.1), noisy (beta 1), skip, equal, myopic
(gamma 0.9). B-Pref sets the skip/equal thresholds relative to the task's returns
(``b_pref_threshold``). One deviation: an exact tie R_A == R_B answers "equal" (B-Pref's
rational label would pick the first segment).

Choices are the strings "a", "b", "equal", "cant_tell"; ``choice_to_mu`` maps them to the
training labels 1, 0, 0.5 and None (dropped).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np

Choice = Literal["a", "b", "equal", "cant_tell"]
CHOICES: tuple[str, ...] = ("a", "b", "equal", "cant_tell")


@dataclass(frozen=True)
class ScriptedTeacher:
    """A B-Pref teacher (see the module docstring for the order the knobs apply in)."""

    beta: float = math.inf
    """Rationality (inverse temperature) of the Boltzmann choice; inf: always the larger return."""
    gamma: float = 1.0
    """Myopic discount: step t of L weighs gamma^(L-1-t); 1 weighs all steps equally."""
    eps_mistake: float = 0.0
    """Probability of flipping the answer."""
    skip_threshold: float | None = None
    """Answer "cant_tell" when both undiscounted returns are <= this (None: never skip)."""
    equal_threshold: float = 0.0
    """Answer "equal" when |R_A - R_B| < this (undiscounted returns)."""
    name: str = "custom"
    """Label for reports."""

    def judge(self, rewards_a: np.ndarray, rewards_b: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Answer N queries from true per-step rewards.

        Args:
            rewards_a, rewards_b: (N, L) true per-step rewards of each pair's two segments.
            rng: source of randomness (Boltzmann sampling, mistakes).

        Returns:
            (N,) array of choices "a", "b", "equal", "cant_tell" (dtype object).
        """
        ra = np.asarray(rewards_a, dtype=np.float64)
        rb = np.asarray(rewards_b, dtype=np.float64)
        if ra.ndim == 1:
            ra, rb = ra[None], rb[None]
        assert ra.ndim == 2 and ra.shape == rb.shape, (ra.shape, rb.shape)
        n, length = ra.shape
        ret_a, ret_b = ra.sum(axis=1), rb.sum(axis=1)

        weights = self.gamma ** np.arange(length - 1, -1, -1, dtype=np.float64)
        da, db = ra @ weights, rb @ weights
        if math.isinf(self.beta):
            prefers_a = da > db
        else:
            logit = np.clip(self.beta * (da - db), -500, 500)
            prefers_a = rng.random(n) < 1.0 / (1.0 + np.exp(-logit))
        if self.eps_mistake > 0:
            prefers_a = prefers_a ^ (rng.random(n) < self.eps_mistake)

        out = np.where(prefers_a, "a", "b").astype(object)
        equal = np.abs(ret_a - ret_b) < self.equal_threshold
        if math.isinf(self.beta):
            equal |= da == db
        out[equal] = "equal"
        if self.skip_threshold is not None:
            out[np.maximum(ret_a, ret_b) <= self.skip_threshold] = "cant_tell"
        return out

    def judge_pairs(self, step_rewards: np.ndarray, pairs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """judge() for (N, 2) index pairs into (S, L) per-step rewards of S segments."""
        r = np.asarray(step_rewards)
        p = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
        return self.judge(r[p[:, 0]], r[p[:, 1]], rng)


def oracle() -> ScriptedTeacher:
    """B-Pref Oracle: always prefers the larger true return."""
    return ScriptedTeacher(name="oracle")


def mistake(eps: float = 0.1) -> ScriptedTeacher:
    """B-Pref Mistake: the oracle's answer flipped with probability eps (0.1 in B-Pref)."""
    return ScriptedTeacher(eps_mistake=eps, name=f"mistake({eps:g})")


def noisy(beta: float = 1.0) -> ScriptedTeacher:
    """B-Pref Noisy (Stoch): Boltzmann choice with rationality beta (1 in B-Pref)."""
    return ScriptedTeacher(beta=beta, name=f"noisy({beta:g})")


def equal(threshold: float) -> ScriptedTeacher:
    """B-Pref Equal: "equal" when |R_A - R_B| < threshold, else the oracle's answer."""
    return ScriptedTeacher(equal_threshold=threshold, name=f"equal({threshold:g})")


def skip(threshold: float) -> ScriptedTeacher:
    """B-Pref Skip: "cant_tell" when both returns are <= threshold, else the oracle's answer."""
    return ScriptedTeacher(skip_threshold=threshold, name=f"skip({threshold:g})")


def myopic(gamma: float = 0.9) -> ScriptedTeacher:
    """B-Pref Myopic: compares sum_t gamma^(L-1-t) r_t, so later steps count more (gamma 0.9)."""
    return ScriptedTeacher(gamma=gamma, name=f"myopic({gamma:g})")


def b_pref_threshold(eps: float, *, mean_episode_return: float, segment_length: int, episode_length: int) -> float:
    """B-Pref's relative skip/equal threshold: eps * mean episode return * L / episode length."""
    return eps * mean_episode_return * segment_length / episode_length


def choice_to_mu(choice: str) -> float | None:
    """Training label for a choice: a -> 1, b -> 0, equal -> 0.5, cant_tell -> None (dropped)."""
    try:
        return {"a": 1.0, "b": 0.0, "equal": 0.5, "cant_tell": None}[choice]
    except KeyError:
        raise ValueError(f"unknown choice {choice!r}; expected one of {CHOICES}") from None


#: Teacher name -> (its factory above, its parameters as the factory takes them: name -> (default,
#: lowest, highest, whether the lowest is allowed)). Synthetic annotators are made from this table.
TEACHERS: dict[str, tuple[Callable[..., ScriptedTeacher], dict[str, tuple[float, float, float, bool]]]] = {
    "oracle": (oracle, {}),
    "mistake": (mistake, {"eps": (0.1, 0.0, 1.0, True)}),
    "noisy": (noisy, {"beta": (1.0, 0.0, math.inf, False)}),
    "equal": (equal, {"threshold": (1.0, 0.0, math.inf, True)}),
    "skip": (skip, {"threshold": (0.0, -math.inf, math.inf, True)}),
    "myopic": (myopic, {"gamma": (0.9, 0.0, 1.0, False)}),
}
