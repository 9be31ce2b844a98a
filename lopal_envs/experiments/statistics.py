"""The paper's statistics: Wilcoxon signed-rank, rank-biserial r, bootstrap 95% CI.

Section IV of the paper compares methods with Wilcoxon signed-rank tests (paired over
sessions, not normally distributed) and reports the matched-pairs rank-biserial
correlation r with a 95% bootstrap confidence interval. The tests and the bootstrap
are scipy's; only r, which scipy does not provide, is written here.

Conventions (also in docs/evaluate.md):

- differences are ``d = x - y`` (``x`` = ``method_a``, ``y`` = ``method_b``);
- ``r = (R+ - R-) / (R+ + R-)`` with ``R+`` (``R-``) the sum of the ranks of ``|d|``
  over the positive (negative) differences: ``r > 0`` means ``method_a`` has the larger
  values (for penalties: ``method_b`` is better), ``r = +-1`` means every session agrees;
- zero differences are dropped before ranking (Wilcoxon's own ``zero_method="wilcox"``,
  used for the test too); if every difference is zero, ``r = 0`` and ``p = 1``.

Rows are plain dicts (as read from a leaderboard CSV, text or numbers), so that any
protocol with a method column and a pairing column can use these functions.
"""

from __future__ import annotations

import math
from collections import defaultdict
from typing import Iterable, Mapping, Sequence

import numpy as np

# scipy.stats (0.4 s) is imported in the two functions that test, so that importing this
# module (lopal-evaluate and lopal-teach at start-up) does not pay for it.

__all__ = [
    "STATISTICS_COLUMNS",
    "compare_methods",
    "format_table",
    "paired_test",
    "rank_biserial",
    "summarize",
]

STATISTICS_COLUMNS = [
    "metric", "method_a", "method_b", "n_pairs", "n_nonzero", "median_a", "median_b",
    "mean_diff", "statistic", "p_value", "r", "ci_low", "ci_high",
]


def rank_biserial(x, y, axis: int = -1):
    """Matched-pairs rank-biserial correlation ``r = (R+ - R-) / (R+ + R-)``.

    Ranks are those of ``|x - y|`` among the non-zero differences (average ranks for
    ties); zero differences are dropped. ``r = 0`` where every difference is zero.

    Parameters
    ----------
    x, y : ndarray, shape (..., n)
        Paired samples along ``axis`` (vectorized so that ``scipy.stats.bootstrap``
        can pass a batch of resamples).
    axis : int

    Returns
    -------
    float or ndarray, shape (...)
        In [-1, 1]; positive where ``x`` tends to be larger.
    """
    d = np.moveaxis(np.asarray(x, dtype=np.float64) - np.asarray(y, dtype=np.float64),
                    axis, -1)
    zeros = np.sum(d == 0, axis=-1, keepdims=True)
    # Zeros rank below every non-zero |d|, so dropping them shifts the other ranks by
    # the number of zeros: no per-row masking needed.
    from scipy import stats

    ranks = stats.rankdata(np.abs(d), axis=-1) - zeros
    r_plus = np.sum(np.where(d > 0, ranks, 0.0), axis=-1)
    r_minus = np.sum(np.where(d < 0, ranks, 0.0), axis=-1)
    total = r_plus + r_minus
    with np.errstate(invalid="ignore", divide="ignore"):
        r = np.where(total > 0, (r_plus - r_minus) / np.where(total > 0, total, 1.0), 0.0)
    return float(r) if r.ndim == 0 else r


def paired_test(x, y, *, n_resamples: int = 9999, confidence_level: float = 0.95,
                ci_method: str = "percentile", seed: int = 0) -> dict:
    """Wilcoxon signed-rank test, rank-biserial r and its bootstrap CI for paired samples.

    Parameters
    ----------
    x, y : ndarray, shape (n,)
        Paired values (e.g. one method's and another's penalties per session).
    n_resamples : int
        Bootstrap resamples (``scipy.stats.bootstrap``, ``paired=True``).
    confidence_level : float
    ci_method : {"percentile", "basic", "BCa"}
        ``"percentile"`` by default: with few sessions r is often +-1 in every resample,
        where BCa is undefined.
    seed : int
        Seed of the bootstrap generator.

    Returns
    -------
    dict
        ``n_pairs``, ``n_nonzero``, ``statistic`` (Wilcoxon's, the smaller rank sum),
        ``p_value`` (two-sided), ``r``, ``ci_low``, ``ci_high``. ``p_value`` is 1 and
        ``r`` 0 when all differences are zero; the CI is NaN for fewer than 2 pairs.
    """
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    if x.ndim != 1 or x.shape != y.shape:
        raise ValueError(f"paired samples must be 1-D of equal length, got {x.shape} and {y.shape}")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        raise ValueError("paired samples contain NaN or inf")
    n = x.shape[0]
    d = x - y
    n_nonzero = int(np.count_nonzero(d))
    out = {"n_pairs": n, "n_nonzero": n_nonzero, "statistic": math.nan, "p_value": math.nan,
           "r": math.nan, "ci_low": math.nan, "ci_high": math.nan}
    if n == 0:
        return out
    out["r"] = rank_biserial(x, y)
    if n_nonzero == 0:
        out.update(statistic=0.0, p_value=1.0, ci_low=0.0, ci_high=0.0)
        return out
    from scipy import stats

    nonzero = d[d != 0]
    if n <= 13 and n_nonzero >= 2 and (n_nonzero < n
                                       or np.unique(np.abs(nonzero)).size < n_nonzero):
        # scipy's method="auto" here (ties or zeros): the exact permutation test over every
        # sign flip, but with its statistic unvectorised (0.3 s a test); the same null
        # distribution vectorised (zeros dropped: each flip of theirs only repeats it),
        # so the same p-value bit for bit
        r_plus = _positive_rank_sum(nonzero)
        out["statistic"] = float(min(r_plus, n_nonzero * (n_nonzero + 1) / 2 - r_plus))
        out["p_value"] = float(stats.permutation_test(
            (nonzero,), _positive_rank_sum, permutation_type="samples", vectorized=True,
            alternative="two-sided").pvalue)
    else:
        result = stats.wilcoxon(x, y, zero_method="wilcox", alternative="two-sided")
        out["statistic"] = float(result.statistic)
        out["p_value"] = float(result.pvalue)
    if n >= 2:
        boot = stats.bootstrap(
            (x, y), rank_biserial, paired=True, vectorized=True, n_resamples=n_resamples,
            confidence_level=confidence_level, method=ci_method,
            rng=np.random.default_rng(seed),
        )
        out["ci_low"] = float(boot.confidence_interval.low)
        out["ci_high"] = float(boot.confidence_interval.high)
    return out


def _positive_rank_sum(d, axis: int = -1):
    """Wilcoxon's R+ of non-zero differences ``d``: the summed ranks of ``|d|`` where
    ``d > 0`` (vectorized for ``scipy.stats.permutation_test``)."""
    from scipy import stats

    return np.sum((d > 0) * stats.rankdata(np.abs(d), axis=axis), axis=axis)


def _number(value) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        return math.nan


def compare_methods(rows: Iterable[Mapping], metric: str, *,
                    group_columns: Sequence[str] = ("env", "track", "n_demos"),
                    method_column: str = "method",
                    pair_columns: Sequence[str] = ("session", "seed"),
                    methods: Sequence[str] | None = None, **test_kwargs) -> list[dict]:
    """:func:`paired_test` between every pair of methods within each group.

    Parameters
    ----------
    rows : iterable of mapping
        Leaderboard rows; ``metric`` is read as a float (non-numeric cells are NaN).
    metric : str
        Column to compare.
    group_columns : sequence of str
        One comparison per distinct value of these columns (the paper: per ``n_demos``).
    method_column : str
    pair_columns : sequence of str
        What pairs two rows of different methods (the paper: the session). Pairs where
        either value is NaN are left out, and so are method pairs with no pair left
        (e.g. a reference metric of a method that generates no reference).
    methods : sequence of str, optional
        Methods and their order (``method_a`` comes first); default: order of appearance.
    **test_kwargs
        Passed to :func:`paired_test`.

    Returns
    -------
    list of dict
        One row per group and method pair: the group columns, then
        :data:`STATISTICS_COLUMNS` (``median_a``, ``median_b`` and ``mean_diff`` over
        the pairs used).
    """
    values: dict[tuple, dict[str, dict[tuple, float]]] = defaultdict(lambda: defaultdict(dict))
    seen: list[str] = []
    for row in rows:
        group = tuple(str(row[c]) for c in group_columns)
        method = str(row[method_column])
        if method not in seen:
            seen.append(method)
        values[group][method][tuple(str(row[c]) for c in pair_columns)] = _number(row[metric])
    order = list(methods) if methods is not None else seen
    out = []
    for group in sorted(values, key=_sort_key):
        by_method = values[group]
        for i, a in enumerate(order):
            for b in order[i + 1:]:
                if a not in by_method or b not in by_method:
                    continue
                pairs = sorted(set(by_method[a]) & set(by_method[b]), key=_sort_key)
                xa = np.array([by_method[a][p] for p in pairs])
                xb = np.array([by_method[b][p] for p in pairs])
                finite = np.isfinite(xa) & np.isfinite(xb)
                xa, xb = xa[finite], xb[finite]
                if xa.size == 0:
                    continue
                out.append({
                    **dict(zip(group_columns, group, strict=True)),
                    "metric": metric, "method_a": a, "method_b": b,
                    **paired_test(xa, xb, **test_kwargs),
                    "median_a": float(np.median(xa)), "median_b": float(np.median(xb)),
                    "mean_diff": float(np.mean(xa - xb)),
                })
    return out


def _sort_key(key: tuple) -> tuple:
    """Sort numerically where cells are numbers (n_demos 2 before 10)."""
    return tuple((0, float(k), "") if _is_number(k) else (1, 0.0, k) for k in key)


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def summarize(rows: Iterable[Mapping], metrics: Sequence[str], *,
              group_columns: Sequence[str] = ("env", "track", "method", "n_demos")
              ) -> list[dict]:
    """Mean, std, median and quartiles of ``metrics`` per group.

    Parameters
    ----------
    rows : iterable of mapping
    metrics : sequence of str
        Columns read as floats; NaN cells (e.g. the lap time of an unfinished lap) are
        left out and ``n`` counts the rest.
    group_columns : sequence of str

    Returns
    -------
    list of dict
        Group columns, ``metric``, ``n``, ``mean``, ``std`` (ddof=1; NaN for n < 2),
        ``median``, ``q25``, ``q75``; groups sorted (numeric cells numerically).
    """
    groups: dict[tuple, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    for row in rows:
        group = tuple(str(row[c]) for c in group_columns)
        for m in metrics:
            groups[group][m].append(_number(row[m]))
    out = []
    for group in sorted(groups, key=_sort_key):
        for m in metrics:
            v = np.array(groups[group][m])
            v = v[np.isfinite(v)]
            n = int(v.size)
            out.append({
                **dict(zip(group_columns, group, strict=True)), "metric": m, "n": n,
                "mean": float(v.mean()) if n else math.nan,
                "std": float(v.std(ddof=1)) if n > 1 else math.nan,
                "median": float(np.median(v)) if n else math.nan,
                "q25": float(np.percentile(v, 25)) if n else math.nan,
                "q75": float(np.percentile(v, 75)) if n else math.nan,
            })
    return out


def format_table(rows: Sequence[Mapping], columns: Sequence[str], *, digits: int = 3) -> str:
    """A fixed-width text table of ``rows`` (floats rounded to ``digits``)."""
    def cell(v):
        if isinstance(v, float):
            return "nan" if math.isnan(v) else f"{v:.{digits}g}" if abs(v) < 1e-3 and v != 0 \
                else f"{v:.{digits}f}"
        return str(v)

    table = [list(columns)] + [[cell(r.get(c, "")) for c in columns] for r in rows]
    widths = [max(len(line[i]) for line in table) for i in range(len(columns))]
    lines = ["  ".join(v.rjust(w) for v, w in zip(line, widths, strict=True)) for line in table]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)
