"""Agreement of two measurement methods a and b on the same items (steps, or subjects'
averages): the figures of the paper's "Quantitative comparison" and its Tables 1-3.

For n pairs (a_i, b_i) with differences d_i = a_i - b_i:

- Pearson's r with its two-sided p (scipy.stats.pearsonr) and N = n.
- Bland-Altman (Bland & Altman 1986, the paper's [20]):
      bias = mean(d)
      RPC  = 1.96 * SD(d)                  reproducibility coefficient (the tables' "1.96*SD")
      CV   = 100 * SD(d) / mean((a + b)/2) coefficient of variation, % of the average
                                           measurement of both methods
  SD is the sample SD (ddof = 1), as Bland & Altman's s, and as the ANOVA below.
- ICC(A,1): two-way model, absolute agreement, single measures (McGraw & Wong 1996, case
  A,1; the same estimate and interval for their cases 2A and 3A), from the n x k table x_ij
  (k = 2 methods as columns):
      MSR = k Σ_i (x̄_i. - x̄)^2 / (n - 1)                        rows (items)
      MSC = n Σ_j (x̄_.j - x̄)^2 / (k - 1)                        columns (methods)
      MSE = [Σ_ij (x_ij - x̄)^2 - SSR - SSC] / ((n - 1)(k - 1))  residual
      ICC(A,1) = (MSR - MSE) / (MSR + (k - 1) MSE + k (MSC - MSE) / n)
  Its 1 - α interval (McGraw & Wong 1996, Table 7), with ρ = ICC(A,1):
      a = k ρ / (n (1 - ρ)),   b = 1 + k ρ (n - 1) / (n (1 - ρ))
      v = (a MSC + b MSE)^2 / [(a MSC)^2 / (k - 1) + (b MSE)^2 / ((n - 1)(k - 1))]
      F* = F_{1-α/2}(n - 1, v),   F_* = F_{1-α/2}(v, n - 1)
      lower = n (MSR - F* MSE) / (F* [k MSC + (kn - k - n) MSE] + n MSR)
      upper = n (F_* MSR - MSE) / (k MSC + (kn - k - n) MSE + n F_* MSR)
  v is computed with a and b multiplied by n (1 - ρ) (it cancels), so that ρ = 1 needs no
  division by zero; identical methods (every difference 0) give ICC 1 with interval (1, 1).

Pairs with a NaN on either side are left out and counted (`n_excluded`). With fewer than
MIN_PAIRS pairs the agreement figures are NaN; means (n >= 1) and SDs (n >= 2) are still given.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
from scipy import stats

MIN_PAIRS = 3
RPC_FACTOR = 1.96  # Bland & Altman's 95% limits: bias ± 1.96 SD
CONFIDENCE = 0.95
NAN = math.nan


@dataclass(frozen=True)
class Agreement:
    """Agreement of method a with method b; units those of the values (cv_pct: %)."""

    n: int  # pairs used
    n_excluded: int  # pairs left out: NaN on either side
    mean_a: float
    sd_a: float
    mean_b: float
    sd_b: float
    pearson_r: float
    pearson_p: float
    bias: float  # mean(a - b)
    rpc: float  # 1.96 SD(a - b)
    cv_pct: float  # 100 SD(a - b) / mean((a + b) / 2)
    icc_a1: float
    icc_a1_ci95: tuple[float, float]


def finite_pairs(a, b) -> tuple[np.ndarray, np.ndarray, int]:
    """(a, b) without the pairs that have a NaN (or inf) on either side, and how many those
    were. a and b: 1-D, the same length."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.ndim != 1 or a.shape != b.shape:
        raise ValueError(f"a and b must be 1-D of one length, got shapes {a.shape} and {b.shape}")
    keep = np.isfinite(a) & np.isfinite(b)
    return a[keep], b[keep], int((~keep).sum())


def pearson(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """(r, two-sided p); NaN for fewer than MIN_PAIRS pairs or a constant side."""
    if len(a) < MIN_PAIRS or np.ptp(a) == 0 or np.ptp(b) == 0:
        return NAN, NAN
    with warnings.catch_warnings():  # near-constant input: scipy warns, the figures stand
        warnings.simplefilter("ignore", stats.NearConstantInputWarning)
        result = stats.pearsonr(a, b)
    return float(result.statistic), float(result.pvalue)


def bland_altman(a: np.ndarray, b: np.ndarray) -> tuple[float, float, float]:
    """(bias, RPC, CV %) of the differences a - b, as defined in the module docstring."""
    if len(a) < MIN_PAIRS:
        return NAN, NAN, NAN
    differences = a - b
    sd_difference = float(np.std(differences, ddof=1))
    average_measurement = float(np.mean((a + b) / 2))
    cv_pct = 100 * sd_difference / average_measurement if average_measurement != 0 else NAN
    return float(np.mean(differences)), RPC_FACTOR * sd_difference, cv_pct


def two_way_mean_squares(ratings: np.ndarray) -> tuple[float, float, float]:
    """(MSR, MSC, MSE) of an (n items, k methods) table, two-way ANOVA without replication."""
    n, k = ratings.shape
    grand_mean = ratings.mean()
    ss_rows = k * float(((ratings.mean(axis=1) - grand_mean) ** 2).sum())
    ss_columns = n * float(((ratings.mean(axis=0) - grand_mean) ** 2).sum())
    ss_error = float(((ratings - grand_mean) ** 2).sum()) - ss_rows - ss_columns
    return ss_rows / (n - 1), ss_columns / (k - 1), max(ss_error, 0.0) / ((n - 1) * (k - 1))


def icc_a1(ratings, confidence: float = CONFIDENCE) -> tuple[float, tuple[float, float]]:
    """ICC(A,1) and its confidence interval (McGraw & Wong 1996; module docstring) of an
    (n items, k methods) table without NaN. NaN where undefined (n < MIN_PAIRS, or no
    variance at all)."""
    ratings = np.asarray(ratings, dtype=np.float64)
    if ratings.ndim != 2 or ratings.shape[1] < 2:
        raise ValueError(f"ratings must be (n items, k >= 2 methods), got {ratings.shape}")
    n, k = ratings.shape
    if n < MIN_PAIRS or not np.isfinite(ratings).all():
        return NAN, (NAN, NAN)
    if (ratings == ratings[:, :1]).all() and np.ptp(ratings) > 0:
        return 1.0, (1.0, 1.0)  # identical methods: the limit of the interval as MSE -> 0
    msr, msc, mse = map(np.float64, two_way_mean_squares(ratings))  # numpy: 0/0 is NaN
    with np.errstate(divide="ignore", invalid="ignore"):
        icc = (msr - mse) / (msr + (k - 1) * mse + k * (msc - mse) / n)
        # a and b of McGraw & Wong, times n (1 - icc)
        a_scaled = k * icc
        b_scaled = n * (1 + (k - 1) * icc) - k * icc
        v = (a_scaled * msc + b_scaled * mse) ** 2 / (
            (a_scaled * msc) ** 2 / (k - 1) + (b_scaled * mse) ** 2 / ((n - 1) * (k - 1)))
        upper_tail = 1 - (1 - confidence) / 2
        f_lower = stats.f.ppf(upper_tail, n - 1, v)
        f_upper = stats.f.ppf(upper_tail, v, n - 1)
        spread = k * msc + (k * n - k - n) * mse
        lower = n * (msr - f_lower * mse) / (f_lower * spread + n * msr)
        upper = n * (f_upper * msr - mse) / (spread + n * f_upper * msr)
    return _finite_or_nan(icc), (_finite_or_nan(lower), _finite_or_nan(upper))


def agreement(a, b) -> Agreement:
    """Every figure of one row of the paper's tables, for methods a and b (1-D, paired)."""
    a, b, n_excluded = finite_pairs(a, b)
    r, p = pearson(a, b)
    bias, rpc, cv_pct = bland_altman(a, b)
    icc, ci95 = icc_a1(np.column_stack([a, b]))
    return Agreement(
        n=len(a), n_excluded=n_excluded,
        mean_a=_mean(a), sd_a=_sd(a), mean_b=_mean(b), sd_b=_sd(b),
        pearson_r=r, pearson_p=p, bias=bias, rpc=rpc, cv_pct=cv_pct,
        icc_a1=icc, icc_a1_ci95=ci95,
    )


def _mean(values: np.ndarray) -> float:
    return float(np.mean(values)) if len(values) else NAN


def _sd(values: np.ndarray) -> float:
    return float(np.std(values, ddof=1)) if len(values) >= 2 else NAN


def _finite_or_nan(value) -> float:
    value = float(value)
    return value if math.isfinite(value) else NAN
