"""Exact quantiles of values that never are in memory together: radix selection over passes.

``np.quantile(values, q)`` (linear method) is a function of the count ``n``, of ``q`` and of
two order statistics of the values (the ``floor(i)``-th and the next one, ``i = (n - 1) q``
computed as NumPy computes it). Each order statistic is found exactly without holding the
values: every value maps to an unsigned key with the order of the floats (the sign bit flipped
for positives, all bits for negatives), and each pass over the data histograms the next 16
bits of the keys that share the prefix found so far (65,536 counts per wanted rank). A float32
takes 2 passes, a float64 4; memory is one chunk of values plus the histograms, whatever ``n``.
The result equals ``np.quantile(values, q)`` of all the values, with ``values`` of their own
dtype and ``q`` a Python float as the untiled filters call it, bit for bit (tested against it):
NumPy interpolates between the two order statistics in the values' dtype (float32 for float32
features), so :func:`linear_quantile` does too.
"""

from __future__ import annotations

from typing import Callable, Iterable, Sequence

import numpy as np

_DIGIT = 16


def _keys(values: np.ndarray) -> np.ndarray:
    """Unsigned keys ordered as the (finite) float ``values``."""
    bits = values.view(np.uint32 if values.dtype.itemsize == 4 else np.uint64)
    top = bits.dtype.type(1) << bits.dtype.type(8 * bits.dtype.itemsize - 1)
    return np.where(bits & top, ~bits, bits | top)


def _value(key: int, dtype: np.dtype) -> float:
    udt = np.uint32 if dtype.itemsize == 4 else np.uint64
    k = udt(key)
    top = udt(1) << udt(8 * dtype.itemsize - 1)
    bits = k ^ top if k & top else ~k
    return float(np.array([bits], udt).view(dtype)[0])


def order_statistics(passes: Callable[[], Iterable[np.ndarray]], ranks: Sequence[int], dtype) -> list[float]:
    """The ``ranks``-th smallest (0-based) of all values that ``passes()`` yields, exactly.

    Parameters
    ----------
    passes : called once per pass (2 for float32, 4 for float64); each call yields the same
        values (finite, of ``dtype``) in chunks, in any order.
    ranks : 0-based ranks, each below the number of values.
    dtype : float32 or float64.

    Examples
    --------
    >>> v = np.array([3.0, -1.0, 2.5, 7.0, -0.5], np.float32)
    >>> order_statistics(lambda: [v[:2], v[2:]], [0, 2, 4], np.float32)
    [-1.0, 2.5, 7.0]
    """
    dtype = np.dtype(dtype)
    if dtype not in (np.float32, np.float64):
        raise ValueError(f"dtype: expected float32 or float64, got {dtype}")
    nbits = 8 * dtype.itemsize
    wanted = sorted(set(int(r) for r in ranks))
    prefix = {r: 0 for r in wanted}
    left = {r: r for r in wanted}
    for shift in range(nbits - _DIGIT, -1, -_DIGIT):
        groups = sorted(set(prefix.values()))
        hist = {p: np.zeros(1 << _DIGIT, np.int64) for p in groups}
        for chunk in passes():
            keys = _keys(np.ascontiguousarray(chunk, dtype))
            digits = (keys >> keys.dtype.type(shift)) & keys.dtype.type((1 << _DIGIT) - 1)
            high = keys >> keys.dtype.type(shift + _DIGIT) if shift + _DIGIT < nbits else None
            for p in groups:
                sel = digits if high is None else digits[high == p]
                hist[p] += np.bincount(sel.astype(np.int64), minlength=1 << _DIGIT)
        for r in wanted:
            cum = np.cumsum(hist[prefix[r]])
            if left[r] >= cum[-1]:
                raise ValueError(f"ranks: {r} is not below the number of values")
            d = int(np.searchsorted(cum, left[r], side="right"))
            left[r] -= int(cum[d - 1]) if d else 0
            prefix[r] = (prefix[r] << _DIGIT) | d
    found = {r: _value(prefix[r], dtype) for r in wanted}
    return [found[int(r)] for r in ranks]


def linear_quantile(n: int, q: float, select: Callable[[Sequence[int]], Sequence[float]],
                    dtype=np.float64) -> float:
    """``np.quantile(values, float(q))`` (method ``linear``) of ``n`` values of ``dtype`` from
    their order statistics: ``select(ranks)`` returns the values of the 0-based ``ranks``; the
    interpolation is in ``dtype``, as NumPy's; NaN when ``n`` is 0.

    Examples
    --------
    >>> v = np.sort(np.random.default_rng(0).normal(size=101)).astype(np.float32)
    >>> linear_quantile(len(v), 0.75, lambda r: v[list(r)], np.float32) == float(np.quantile(v, 0.75))
    True
    """
    if n == 0:
        return float("nan")
    kind = np.dtype(dtype).type
    q64 = np.float64(q)
    virtual = (n - 1) * q64   # as numpy's linear method computes it
    if virtual >= n - 1:
        return float(select([n - 1])[0])
    if virtual < 0:
        return float(select([0])[0])
    lo = int(np.floor(virtual))
    gamma = float(virtual - lo)   # a Python float: NumPy's weak promotion keeps the values' dtype
    a, b = (kind(x) for x in select([lo, lo + 1]))
    diff = b - a
    return float(b - diff * kind(1 - gamma) if gamma >= 0.5 else a + diff * kind(gamma))   # numpy's _lerp


__all__ = ["linear_quantile", "order_statistics"]
