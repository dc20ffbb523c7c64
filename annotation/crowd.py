"""Agreement and crowd models on plain arrays: Krippendorff's alpha, majority vote, Dawid-Skene. No Django.

Answers are coded 0 = A better, 1 = B better, 2 = about equal (``VALUES``); "can't tell" is a
missing value and never reaches these functions. A judgement is one entry of three parallel
integer arrays: ``units`` (which pair), ``workers`` (which annotator), ``labels`` (the answer).
"""

from dataclasses import dataclass

import krippendorff
import numpy as np

#: The nominal values, in code order.
VALUES = ("a", "b", "equal")
N_VALUES = len(VALUES)


def value_counts(*, units: np.ndarray, labels: np.ndarray, n_units: int, n_values: int = N_VALUES) -> np.ndarray:
    """How many answers of each value every unit got: an (n_units, n_values) integer array."""
    counts = np.zeros((n_units, n_values), dtype=np.int64)
    np.add.at(counts, (np.asarray(units, dtype=np.int64), np.asarray(labels, dtype=np.int64)), 1)
    return counts


def alpha_nominal(counts: np.ndarray) -> float | None:
    """Krippendorff's alpha at the nominal level from per-unit value counts (the krippendorff package).

    Returns None where alpha is undefined: no unit with two answers, or every pairable answer
    the same (no expected disagreement).
    """
    counts = np.asarray(counts)
    pairable = counts[counts.sum(axis=1) >= 2] if counts.size else counts
    if len(pairable) == 0 or np.count_nonzero(pairable.sum(axis=0)) < 2:
        return None
    value = float(krippendorff.alpha(value_counts=pairable, level_of_measurement="nominal"))
    return value if np.isfinite(value) else None


def unit_coincidences(counts: np.ndarray) -> np.ndarray:
    """Each unit's contribution to Krippendorff's coincidence matrix: (n_units, K, K), zero below two answers.

    For a unit with value counts n (m answers), o_ck = (n_c n_k - [c = k] n_c) / (m - 1). The
    matrix of the whole set is the sum over units, so leaving answers or units out, or
    resampling units, changes a sum instead of requiring a recount.
    """
    counts = np.asarray(counts, dtype=np.float64)
    m = counts.sum(axis=1)
    outer = counts[:, :, None] * counts[:, None, :]
    idx = np.arange(counts.shape[1])
    outer[:, idx, idx] -= counts
    scale = np.where(m >= 2, 1.0 / np.maximum(m - 1, 1), 0.0)
    return outer * scale[:, None, None]


def alpha_from_coincidences(coincidences: np.ndarray) -> np.ndarray:
    """Nominal alpha of one (K, K) coincidence matrix or of a stack (..., K, K); NaN where undefined.

    alpha = 1 - D_o / D_e with D_o = n - sum_c o_cc and D_e = (n^2 - sum_c n_c^2) / (n - 1), where
    n_c are the matrix's row sums and n their total: the same figure as alpha_nominal.
    """
    o = np.asarray(coincidences, dtype=np.float64)
    n_c = o.sum(axis=-1)
    n = n_c.sum(axis=-1)
    observed = n - np.trace(o, axis1=-2, axis2=-1)
    expected = (n * n - (n_c * n_c).sum(axis=-1)) / np.where(n > 1, n - 1, np.nan)
    with np.errstate(divide="ignore", invalid="ignore"):
        value = 1.0 - observed / expected
    defined = (n > 1) & ((n_c > 1e-12).sum(axis=-1) >= 2) & (expected > 1e-12)
    return np.where(defined, value, np.nan)


def alpha_bootstrap(
    counts: np.ndarray, *, rng: np.random.Generator, n_resamples: int = 1000, level: float = 0.95
) -> tuple[float, float] | None:
    """A percentile bootstrap interval of alpha, resampling units (pairs) with replacement.

    A unit enters alpha only through its value counts, and units with the same counts
    contribute the same coincidences, so resampling n units with replacement is drawing how
    many times each distinct count row comes up: one multinomial draw over the distinct rows,
    with their shares as probabilities (``bootstrap_pattern_weights``). With at most a few
    answers per unit there are a few dozen distinct rows, so the cost no longer grows with the
    units: a thousand resamples of 100,000 units take milliseconds, the same as of 1,000. The
    resampled sets, and so the interval's distribution, are those of drawing units one by one.
    """
    patterns, weights = bootstrap_pattern_weights(counts, rng=rng, n_resamples=n_resamples)
    if patterns is None:
        return None
    k = patterns.shape[1]
    values = alpha_from_coincidences(
        (weights @ unit_coincidences(patterns).reshape(len(patterns), -1)).reshape(-1, k, k)
    )
    draws = values[np.isfinite(values)]
    if len(draws) == 0:
        return None
    tail = (1 - level) / 2
    lo, hi = np.quantile(draws, [tail, 1 - tail])
    return float(lo), float(hi)


def bootstrap_pattern_weights(
    counts: np.ndarray, *, rng: np.random.Generator, n_resamples: int
) -> tuple[np.ndarray | None, np.ndarray | None]:
    """The distinct count rows of the pairable units, and per resample how often each is drawn.

    Returns (patterns (P, K), weights (n_resamples, P)); each weights row sums to the number of
    pairable units. (None, None) below two pairable units. Separate from alpha_bootstrap so a
    test can rebuild every resample as a list of units and recount it.
    """
    counts = np.asarray(counts)
    pairable = counts[counts.sum(axis=1) >= 2]
    n_units = len(pairable)
    if n_units < 2:
        return None, None
    patterns, frequency = np.unique(pairable, axis=0, return_counts=True)
    weights = rng.multinomial(n_units, frequency / n_units, size=n_resamples).astype(np.float64)
    return patterns, weights


def alpha_without_each(
    *,
    units: np.ndarray,
    workers: np.ndarray,
    labels: np.ndarray,
    n_units: int,
    n_workers: int,
    n_values: int = N_VALUES,
) -> np.ndarray:
    """Alpha of the whole set with each annotator's answers left out: (n_workers,), NaN where undefined.

    From one coincidence matrix: leaving an annotator out changes only the units they answered,
    so their alpha is that of the total minus, per answer, the unit's contribution with and
    without it (one pass over the answers, not one alpha computation per annotator).
    """
    units = np.asarray(units, dtype=np.int64)
    labels = np.asarray(labels, dtype=np.int64)
    workers = np.asarray(workers, dtype=np.int64)
    counts = value_counts(units=units, labels=labels, n_units=n_units, n_values=n_values)
    total = unit_coincidences(counts).sum(axis=0)
    with_answer = unit_coincidences(counts[units])
    without_answer = unit_coincidences(counts[units] - np.eye(n_values, dtype=np.int64)[labels])
    removed = np.zeros((n_workers, n_values, n_values))
    np.add.at(removed, workers, with_answer - without_answer)
    out = alpha_from_coincidences(total[None] - removed)
    answered = np.bincount(workers, minlength=n_workers) > 0
    return np.where(answered, out, np.nan)


def majority_labels(counts: np.ndarray) -> np.ndarray:
    """The strict plurality value of every unit, or -1 where the top is tied or there are no answers."""
    counts = np.asarray(counts)
    top = counts.max(axis=1)
    tied = (counts == top[:, None]).sum(axis=1) > 1
    labels = counts.argmax(axis=1)
    labels[tied | (top == 0)] = -1
    return labels


def loo_majority_agreement(
    *, units: np.ndarray, workers: np.ndarray, labels: np.ndarray, n_units: int, n_workers: int
) -> tuple[np.ndarray, np.ndarray]:
    """Per annotator: how often their answer equals the strict majority of the *other* answers on the unit.

    Returns (agreed, compared), each (n_workers,): answers where the others had a strict
    majority, and those of them that matched it.
    """
    counts = value_counts(units=units, labels=labels, n_units=n_units)
    others = counts[units] - np.eye(N_VALUES, dtype=np.int64)[labels]
    majority = majority_labels(others)
    compared = majority >= 0
    agreed = compared & (majority == labels)
    return (
        np.bincount(workers, weights=agreed, minlength=n_workers).astype(np.int64),
        np.bincount(workers, weights=compared, minlength=n_workers).astype(np.int64),
    )


@dataclass(frozen=True)
class DawidSkeneResult:
    """What Dawid-Skene estimated."""

    #: (n_units, K): posterior probability of each true value per unit.
    posteriors: np.ndarray
    #: (n_units,): the most probable value per unit, -1 for units without answers.
    labels: np.ndarray
    #: (n_workers, K, K): P(annotator answers l | true value k), rows sum to 1.
    confusion: np.ndarray
    #: (K,): prior of each true value.
    priors: np.ndarray
    iterations: int
    log_likelihood: float


def _posteriors(
    log_confusion: np.ndarray, log_priors: np.ndarray, *, units: np.ndarray, cell: np.ndarray, n_units: int
) -> tuple[np.ndarray, np.ndarray]:
    """Dawid-Skene's E-step: the (K, n_units) posteriors of the true values, and each unit's log evidence."""
    k = len(log_priors)
    log_post = np.empty((k, n_units))
    for true in range(k):
        log_post[true] = log_priors[true] + np.bincount(
            units, weights=log_confusion[:, true, :].ravel()[cell], minlength=n_units
        )
    top = np.maximum.reduce(log_post, axis=0)
    post = np.exp(log_post - top)
    total = post.sum(axis=0)
    post /= total
    return post, top + np.log(total)


def dawid_skene(
    *,
    units: np.ndarray,
    workers: np.ndarray,
    labels: np.ndarray,
    n_units: int,
    n_workers: int,
    n_classes: int = N_VALUES,
    max_iter: int = 100,
    tol: float = 1e-7,
    smoothing: float = 0.01,
    start: tuple[np.ndarray, np.ndarray] | None = None,
) -> DawidSkeneResult:
    """Dawid & Skene (1979): EM over one confusion matrix per annotator, started from the vote shares.

    M-step: class priors and confusion matrices from the current posteriors (plus a small
    Dirichlet ``smoothing`` count so no probability is zero). E-step: each unit's posterior is
    prior times the product of its answers' confusion entries. Stops when the log-likelihood
    changes by less than ``tol`` (relative) or after ``max_iter`` rounds.

    ``start``: (confusion (n_workers, K, K), priors (K,)) of an earlier fit (a warm start): the
    first posteriors are an E-step from them instead of the vote shares. When the answers changed
    little since that fit, EM is already near its optimum and stops after a few rounds.
    """
    # Answers sorted by unit, and the posteriors stored class by class ((K, n_units)): every step is
    # then a bincount, a gather from a small table, or an elementwise pass over contiguous rows
    # (no per-row reduction over a short last axis). At 2 million answers a round takes ~60 ms.
    order = np.argsort(np.asarray(units, dtype=np.int64), kind="stable")
    units = np.asarray(units, dtype=np.int64)[order]
    workers = np.asarray(workers, dtype=np.int64)[order]
    labels = np.asarray(labels, dtype=np.int64)[order]
    k = n_classes
    post = value_counts(units=units, labels=labels, n_units=n_units, n_values=k).astype(float).T.copy()
    answered = post.sum(axis=0) > 0
    post[:, answered] /= post[:, answered].sum(axis=0)
    post[:, ~answered] = 1.0 / k
    cell = workers * k + labels
    everyone = bool(answered.all())
    if start is not None:
        post = _posteriors(np.log(start[0]), np.log(start[1]), units=units, cell=cell, n_units=n_units)[0]
    previous, log_likelihood, iterations = -np.inf, -np.inf, 0
    for iterations in range(1, max_iter + 1):  # noqa: B007 (reported below)
        priors = (post.sum(axis=1) if everyone else post[:, answered].sum(axis=1)) + smoothing
        priors /= priors.sum()
        confusion = np.empty((n_workers, k, k))
        for true in range(k):
            confusion[:, true, :] = np.bincount(cell, weights=post[true][units], minlength=n_workers * k).reshape(
                n_workers, k
            )
        confusion += smoothing
        confusion /= confusion.sum(axis=2, keepdims=True)
        post, log_evidence = _posteriors(np.log(confusion), np.log(priors), units=units, cell=cell, n_units=n_units)
        log_likelihood = float(log_evidence[answered].sum())
        if abs(log_likelihood - previous) <= tol * max(1.0, abs(log_likelihood)):
            break
        previous = log_likelihood
    post = post.T.copy()
    out = post.argmax(axis=1)
    out[~answered] = -1
    return DawidSkeneResult(
        posteriors=post,
        labels=out,
        confusion=confusion,
        priors=priors,
        iterations=iterations,
        log_likelihood=log_likelihood,
    )
