"""The counter-based random streams of quadnav.noise: Philox4x64-10 against NumPy's own, the
ziggurat's normals against the normal distribution, and streams, seeds, lanes and blocks
independent of each other beyond chance."""

from __future__ import annotations

import numpy as np
import pytest
from numba import njit
from scipy import stats

from quadnav.noise import (
    DOMAIN_RUN,
    gauss_markov_coefficients,
    gauss_markov_sequence,
    lane_normals,
    normal1,
    normal4,
    normal_rows,
    philox4x64,
    run_generator,
    stream_key,
    uniform_rows,
)

U64 = np.uint64


def _numpy_block(key, counter):
    """NumPy's Philox output for ``counter`` (it increments its counter before each block)."""
    before = np.array(counter, dtype=np.uint64)
    c = int(before[0]) + (int(before[1]) << 64) + (int(before[2]) << 128) + (int(before[3]) << 192)
    c = (c - 1) % 2**256
    return np.random.Philox(key=np.asarray(key, dtype=np.uint64), counter=c).random_raw(4)


@pytest.mark.parametrize("seed", range(6))
def test_philox_is_numpys(seed):
    rng = np.random.default_rng(seed)
    key = rng.integers(0, 2**64, size=2, dtype=np.uint64)
    counter = rng.integers(0, 2**64, size=4, dtype=np.uint64)
    if seed == 0:
        key[:] = 0
        counter[:] = [1, 0, 0, 0]
    got = philox4x64(*(U64(c) for c in counter), U64(key[0]), U64(key[1]))
    np.testing.assert_array_equal(np.array(got, dtype=np.uint64), _numpy_block(key, counter))


def test_run_generator_is_philox_in_its_own_domain():
    key = stream_key(5, 3)
    raw = run_generator(key).bit_generator.random_raw(4)
    np.testing.assert_array_equal(raw, philox4x64(U64(1), U64(0), U64(0), U64(DOMAIN_RUN), *key))


def test_normals_are_standard_normal():
    z = normal_rows(stream_key(0, 1), 500_000, 4).ravel()  # 2 million
    n = z.size
    assert stats.kstest(z, "norm").pvalue > 1e-3
    assert abs(z.mean()) < 5 / np.sqrt(n)
    assert abs(z.var() - 1.0) < 5 * np.sqrt(2.0 / n)
    assert abs(stats.skew(z)) < 5 * np.sqrt(6.0 / n)
    assert abs(stats.kurtosis(z)) < 5 * np.sqrt(24.0 / n)
    # the tails, past the ziggurat's base layer (3.654) too: binomial counts within 5 sd
    for c in (1.0, 2.0, 3.0, 3.6541528853610088, 4.0):
        p = 2 * stats.norm.sf(c)
        assert abs(np.count_nonzero(np.abs(z) > c) - n * p) < 5 * np.sqrt(n * p * (1 - p)) + 2


@njit
def _tail_counts(key, n, cuts):
    """How many of ``n`` normals (four per counter) lie beyond each of ``cuts`` in size."""
    counts = np.zeros(cuts.shape[0], dtype=np.int64)
    for i in range(n // 4):
        z = normal4(key, i, 0, 0)
        for w in range(4):
            a = abs(z[w])
            for c in range(cuts.shape[0]):
                if a > cuts[c]:
                    counts[c] += 1
    return counts


def test_the_tail_past_the_base_layer_has_its_whole_mass():
    """Past the ziggurat's base layer (r = 3.654) the normals come from Marsaglia's tail
    method, which rejects about 6 % of its tries. A version that started the ziggurat again
    on such a rejection, instead of trying the tail again, drew 6 % too few normals there (a
    tail 6.5 sd short over 4e7 draws, found by a review); 5e7 draws see a 1 % error at 1.1
    sd and that one at 7 sd."""
    n = 50_000_000
    cuts = np.array([3.6541528853610088, 4.0, 4.5])
    got = _tail_counts(stream_key(11, 7), n, cuts)
    for c, k in zip(cuts, got, strict=True):
        p = 2 * stats.norm.sf(c)
        assert abs(k - n * p) < 4.5 * np.sqrt(n * p * (1 - p)), (c, k, n * p)


def test_uniforms_are_uniform():
    u = uniform_rows(stream_key(0, 2), 200_000, 2).ravel()
    assert u.min() >= 0.0 and u.max() < 1.0
    assert stats.kstest(u, "uniform").pvalue > 1e-3


def test_a_sample_depends_on_its_counter_only():
    key = stream_key(9, 4)
    long = normal_rows(key, 300, 7)
    np.testing.assert_array_equal(normal_rows(key, 20, 7), long[:20])
    # a narrower row is the first columns of a wider one: a sensor that uses fewer values of
    # its sample leaves the others where they are
    np.testing.assert_array_equal(normal_rows(key, 300, 3), long[:, :3])
    np.testing.assert_array_equal(lane_normals(key, 300, 2, 7)[:, 0], long)
    # the same key gives the same numbers, bit for bit
    np.testing.assert_array_equal(normal_rows(stream_key(9, 4), 300, 7), long)


def test_the_first_normal_alone_is_the_first_of_four():
    key = stream_key(3, 2)
    for index in range(0, 200_000, 97):  # some in the ziggurat's slow path (0.6 %)
        assert normal1(key, index, 1, 1) == normal4(key, index, 1, 1)[0]


@pytest.mark.parametrize("shape", [(5000,), (3000, 3), (800, 2, 4), (1,), (2, 3)])
def test_gauss_markov_sequence_is_scipys_lfilter_bit_for_bit(shape):
    """The compiled recursion gives SciPy's direct-form filter's numbers to the bit, column
    for column, from the stationary start, in any shape (an independent implementation)."""
    from scipy.signal import lfilter

    z = normal_rows(stream_key(5, 1), int(np.prod(shape)), 1)[:, 0].reshape(shape)
    sigma, tc, rate = 0.7, 3.0, 100.0
    got = gauss_markov_sequence(sigma, tc, rate, z)
    phi, q = gauss_markov_coefficients(sigma, tc, rate)
    want = np.empty_like(z)
    want[0] = sigma * z[0]
    if shape[0] > 1:
        want[1:], _ = lfilter([q], [1.0, -phi], z[1:], axis=0, zi=(phi * want[0])[np.newaxis])
    assert got.shape == z.shape
    np.testing.assert_array_equal(got, want)
    # and from a strided view (a column of a wider array), as the sensors pass it
    wide = np.stack([z, -z], axis=-1)
    np.testing.assert_array_equal(gauss_markov_sequence(sigma, tc, rate, wide[..., 0]), want)


def _max_abs_correlation(rows: np.ndarray) -> float:
    c = np.corrcoef(rows)
    return float(np.max(np.abs(c[~np.eye(c.shape[0], dtype=bool)])))


def test_streams_seeds_lanes_and_blocks_are_uncorrelated():
    """Sequences that must be independent, 40,000 samples each: the 12 streams of one seed,
    one stream of 12 seeds (consecutive seeds, as a campaign's are not), 12 lanes, 12 blocks,
    and the lag-1 pairs of each. The largest of the 66 pairwise correlations of 12 independent
    sequences exceeds 4.5 / sqrt(n) with probability about 66 x 7e-6."""
    n = 40_000
    bound = 4.5 / np.sqrt(n)
    groups = {
        "streams": [normal_rows(stream_key(0, i), n, 1)[:, 0] for i in range(12)],
        "seeds": [normal_rows(stream_key(s, 3), n, 1)[:, 0] for s in range(12)],
        "lanes": list(lane_normals(stream_key(1, 4), n, 12, 1)[:, :, 0].T),
        "blocks": list(normal_rows(stream_key(2, 5), n, 48)[:, ::4].T),
        "words": list(normal_rows(stream_key(3, 6), n, 12).T),
    }
    for name, seqs in groups.items():
        assert _max_abs_correlation(np.array(seqs)) < bound, name
    lagged = [np.corrcoef(s[:-1], s[1:])[0, 1] for s in groups["streams"]]
    assert np.max(np.abs(lagged)) < bound


def test_stream_keys_differ():
    keys = {tuple(stream_key(s, i)) for s in range(50) for i in range(70)}
    assert len(keys) == 50 * 70
