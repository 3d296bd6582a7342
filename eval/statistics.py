"""How much a success rate, or a difference between two methods, can be trusted: pure functions.

Why: on ``test`` Overall rests on a few dozen pick-and-place episodes, so one episode moves it by
several points, and a 4-vs-3 "win" is noise. Every rate the benchmark reports therefore carries its
count and a 95 % Wilson score interval (it stays inside [0, 1] and keeps its coverage near 0 % and
100 %, where the normal approximation collapses to a zero-width interval), and two methods scored
on the same episodes are compared with McNemar's exact test: only the episodes on which they
disagree carry information, and under "no difference" each of those is a fair coin.

Computed with ``math`` alone (no scipy): the binomial tail is summed exactly with ``math.comb``.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from fractions import Fraction


def wilson_interval(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """The Wilson score interval ``(lower, upper)`` of ``successes`` out of ``n`` trials, as fractions
    in [0, 1]; ``z = 1.96`` is the two-sided 95 % interval. ``n = 0`` has no interval and raises."""
    if (
        isinstance(successes, bool)
        or isinstance(n, bool)
        or not isinstance(successes, int)
        or not isinstance(n, int)
    ):
        raise TypeError(f"wilson_interval takes integer counts, got successes={successes!r}, n={n!r}")
    if n <= 0:
        raise ValueError(f"wilson_interval: n must be >= 1 (no trials, no interval), got n={n}")
    if not 0 <= successes <= n:
        raise ValueError(f"wilson_interval: successes must be in 0..n={n}, got {successes}")
    if not z > 0:
        raise ValueError(f"wilson_interval: z must be > 0, got {z}")
    p = successes / n
    z2 = z * z
    denominator = 1 + z2 / n
    centre = (p + z2 / (2 * n)) / denominator
    half = z * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n)) / denominator
    # At 0/n and n/n the bound is exactly 0 or 1; floating point would leave a 1e-17 either side.
    lower = 0.0 if successes == 0 else max(0.0, min(p, centre - half))
    upper = 1.0 if successes == n else min(1.0, max(p, centre + half))
    return lower, upper


@dataclass(frozen=True)
class RateCount:
    """One success rate with its count: ``successes`` of ``n`` and the 95 % Wilson bounds (fractions;
    all ``None`` bounds when ``n == 0``). This is the shape ``metrics.json`` stores under ``intervals``."""

    successes: int
    n: int
    low: float | None
    high: float | None

    @property
    def rate(self) -> float | None:
        return self.successes / self.n if self.n else None

    def to_dict(self) -> dict:
        return {"successes": self.successes, "n": self.n, "low": self.low, "high": self.high}


def count_rate(flags: Iterable[bool | None]) -> RateCount:
    """Count the True among the non-None ``flags`` (None: the stage did not run, so it is not a trial)."""
    values = [bool(f) for f in flags if f is not None]
    k, n = sum(values), len(values)
    low, high = wilson_interval(k, n) if n else (None, None)
    return RateCount(k, n, low, high)


def binomial_two_sided_p(k: int, n: int) -> float:
    """Exact two-sided p-value of ``k`` successes in ``n`` fair-coin trials: twice the smaller tail,
    capped at 1 (for p = 1/2 the distribution is symmetric, so this equals summing every outcome at
    most as likely as ``k``)."""
    if n < 0 or not 0 <= k <= n:
        raise ValueError(f"binomial_two_sided_p: need 0 <= k <= n, got k={k}, n={n}")
    if n == 0:
        return 1.0
    tail = sum(math.comb(n, i) for i in range(min(k, n - k) + 1))
    return float(min(Fraction(1), Fraction(2 * tail, 2**n)))


@dataclass(frozen=True)
class McNemarResult:
    """Paired outcomes of a baseline A and a method B over the same trials. ``b``: A succeeded and B
    failed; ``c``: B succeeded and A failed (the discordant pairs); ``both`` / ``neither`` the
    concordant ones. ``p_value`` is McNemar's exact two-sided test of "A and B succeed equally often"."""

    both: int
    b: int
    c: int
    neither: int
    p_value: float

    @property
    def pairs(self) -> int:
        return self.both + self.b + self.c + self.neither


def mcnemar_exact(b: int, c: int) -> float:
    """McNemar's exact two-sided p-value from the discordant counts: under no difference, each of the
    ``b + c`` discordant pairs favours either side with probability 1/2 (binomial, not chi-square,
    because ``b + c`` is small here). No discordant pairs: p = 1."""
    if b < 0 or c < 0:
        raise ValueError(f"mcnemar_exact: discordant counts must be >= 0, got b={b}, c={c}")
    return binomial_two_sided_p(min(b, c), b + c)


def mcnemar_paired(baseline: Iterable[bool], other: Iterable[bool]) -> McNemarResult:
    """The McNemar table of two equally long sequences of per-trial successes (same trials, same order)."""
    a, o = [bool(x) for x in baseline], [bool(x) for x in other]
    if len(a) != len(o):
        raise ValueError(
            f"mcnemar_paired: {len(a)} baseline outcomes vs {len(o)} others; pair the same trials"
        )
    both = sum(x and y for x, y in zip(a, o))
    b = sum(x and not y for x, y in zip(a, o))
    c = sum(y and not x for x, y in zip(a, o))
    return McNemarResult(both, b, c, len(a) - both - b - c, mcnemar_exact(b, c))
