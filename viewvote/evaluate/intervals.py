"""Confidence intervals of a binomial proportion (a success count out of ``n`` trials).

:func:`wilson_interval` is the Wilson score interval: unlike the normal-approximation (Wald)
interval it stays inside ``[0, 1]``, is not empty at 0 or ``n`` successes and keeps close to its
nominal coverage for the small counts of a study (tens of objects per network).
"""

from __future__ import annotations

import math
import operator
from statistics import NormalDist
from typing import SupportsIndex

from ..errors import SettingsError

__all__ = ["wilson_interval"]


def _count(value: object, name: str) -> int:
    """``value`` as an int (Python or NumPy integer; no bool, no float)."""
    if isinstance(value, SupportsIndex) and not isinstance(value, bool):
        return operator.index(value)
    raise SettingsError(f"{name} must be an integer, got {value!r}")


def wilson_interval(successes: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    r"""The Wilson score interval of the proportion ``successes / n``.

    With :math:`\hat p = k / n` and :math:`z = \Phi^{-1}\left(\tfrac{1 + c}{2}\right)` (the
    standard normal quantile; :math:`z \approx 1.95996` for :math:`c = 0.95`),

    .. math::

        \text{centre} = \frac{\hat p + \frac{z^2}{2n}}{1 + \frac{z^2}{n}}, \qquad
        \text{half-width} = \frac{z}{1 + \frac{z^2}{n}} \sqrt{\frac{\hat p (1 - \hat p)}{n} + \frac{z^2}{4 n^2}},

    and the interval is ``(centre - half-width, centre + half-width)``. The bound is exactly 0
    at :math:`k = 0` and exactly 1 at :math:`k = n` (where the formula gives them up to rounding),
    as in ``scipy.stats.binomtest(k, n).proportion_ci(method="wilson")``.

    Parameters
    ----------
    successes : int
        :math:`k`, the number of successes, in ``[0, n]``.
    n : int
        The number of trials, ``>= 0``.
    confidence : float
        Two-sided confidence level :math:`c`, in ``(0, 1)``.

    Returns
    -------
    (float, float)
        ``(low, high)``, fractions with ``0 <= low <= k / n <= high <= 1``; ``(0.0, 1.0)`` for
        ``n == 0`` (no trials tell nothing).

    Raises
    ------
    SettingsError
        ``n < 0``, ``successes`` outside ``[0, n]``, a non-integer count, or ``confidence``
        outside ``(0, 1)``.

    Examples
    --------
    >>> low, high = wilson_interval(8, 10)
    >>> round(low, 4), round(high, 4)
    (0.4902, 0.9433)
    """
    k, trials = _count(successes, "successes"), _count(n, "n")
    if trials < 0:
        raise SettingsError(f"the number of trials must be >= 0, got {trials}")
    if not 0 <= k <= trials:
        raise SettingsError(f"successes must lie in [0, n] = [0, {trials}], got {k}")
    c = float(confidence)
    if not 0.0 < c < 1.0:
        raise SettingsError(f"confidence must lie in (0, 1), got {confidence!r}")
    if trials == 0:
        return 0.0, 1.0
    z = NormalDist().inv_cdf(0.5 + 0.5 * c)
    p = k / trials
    z2n = z * z / trials
    centre = (p + z2n / 2.0) / (1.0 + z2n)
    half = z / (1.0 + z2n) * math.sqrt(p * (1.0 - p) / trials + z2n / (4.0 * trials))
    low = 0.0 if k == 0 else max(0.0, centre - half)
    high = 1.0 if k == trials else min(1.0, centre + half)
    return low, high
