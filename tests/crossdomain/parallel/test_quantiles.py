"""Streaming quantiles: np.quantile of all the values, bit for bit, from passes over chunks."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from crossdomain.parallel.quantiles import linear_quantile, order_statistics


def _quantile(values, q, chunk):
    parts = [values[i:i + chunk] for i in range(0, len(values), chunk)]
    return linear_quantile(len(values), q, lambda ranks: order_statistics(lambda: iter(parts), ranks, values.dtype),
                           values.dtype)


@settings(max_examples=60, deadline=None)
@given(n=st.integers(1, 400), q=st.floats(0.0, 1.0), chunk=st.integers(1, 97), dtype=st.sampled_from(["f4", "f8"]),
       seed=st.integers(0, 2**31), ties=st.booleans())
def test_equals_numpy_quantile_bit_for_bit(n, q, chunk, dtype, seed, ties):
    rng = np.random.default_rng(seed)
    values = rng.normal(0, 10, n) * rng.choice([1e-3, 1.0, 1e5], n)
    if ties:
        values = np.round(values)   # many equal values, -0.0 and 0.0 among them
    values = values.astype(dtype)
    got = _quantile(values, q, chunk)
    want = float(np.quantile(values, q))              # in the values' dtype, as the untiled filters call it
    assert got == want or (got == 0 and want == 0), (got, want)


def test_float32_values_interpolate_in_float32_as_the_untiled_filters_do():
    """200 float32 cases: every one equals np.quantile of the float32 values (many differ from
    the float64 quantile of the same values, which the tiled path used to give)."""
    rng = np.random.default_rng(7)
    differ = 0
    for case in range(200):
        values = (rng.normal(0, 1, int(rng.integers(2, 60))) * 10.0 ** rng.integers(-3, 4)).astype(np.float32)
        q = float(rng.uniform(0, 1))
        want = float(np.quantile(values, q))
        assert _quantile(values, q, 64) == want, (case, q)
        differ += want != float(np.quantile(values.astype(np.float64), q))
    assert differ > 15


def test_order_statistics_of_many_chunks_and_bad_ranks():
    values = np.random.default_rng(1).uniform(-5, 5, 10_000).astype(np.float32)
    ranks = [0, 1, 4999, 5000, 9999]
    assert order_statistics(lambda: np.array_split(values, 13), ranks, np.float32) == \
        [float(x) for x in np.sort(values)[ranks]]
    with pytest.raises(ValueError, match="ranks"):
        order_statistics(lambda: [values], [10_000], np.float32)
    with pytest.raises(ValueError, match="dtype"):
        order_statistics(lambda: [values], [0], np.int32)
    assert np.isnan(linear_quantile(0, 0.5, lambda r: []))
