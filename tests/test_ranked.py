"""Tests for sumtree.RankedPriorities against a brute-force reference (np.lexsort on every query)."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from sumtree import INDEX_BITS, NOT_STORED, RankedPriorities, _sample_ranked, _select
from reference import assert_frequencies, item, last_write_wins, slice_probabilities

P_THRESHOLD = 1e-3
# probabilities() may be formed in another order (or as differences of a cumulative sum) than
# the reference; 1e-9 still separates neighbouring ranks (relative gap ~ alpha / n) for n << 1e8.
RTOL_REFERENCE = 1e-9
# stratification slack on the probability scale [0, 1]
SEGMENT_TOL = 1e-9
PROPERTY_SETTINGS = settings(max_examples=60, deadline=None, derandomize=True)


# ----------------------------------------------------------------------------
# brute-force reference
# ----------------------------------------------------------------------------


class Reference:
    def __init__(self, capacity, alpha):
        self.alpha = alpha
        self.priorities = np.zeros(capacity, dtype=np.float32)
        self.stored = np.zeros(capacity, dtype=bool)

    @property
    def n(self):
        return int(self.stored.sum())

    def update(self, indices, priorities):
        idx, pri = last_write_wins(indices, priorities)
        self.priorities[idx] = pri.astype(np.float32)
        self.stored[idx] = True

    def order(self):
        """Stored indices by rank: float32 priority descending, then index ascending."""
        stored = np.flatnonzero(self.stored)
        return stored[np.lexsort((stored, -self.priorities[stored]))]  # last key is the primary one

    def ranks(self):
        ranks = np.zeros(self.stored.size, dtype=np.int64)
        ranks[self.order()] = np.arange(1, self.n + 1)
        return ranks

    def rank_probabilities(self):
        """Probability of rank k = 1..n."""
        weights = np.arange(1, self.n + 1, dtype=np.float64) ** -self.alpha
        return weights / weights.sum()

    def probabilities(self):
        probabilities = np.zeros(self.stored.size)
        probabilities[self.order()] = self.rank_probabilities()
        return probabilities


def random_priorities(rng, n):
    """Half continuous, half from a few values (many ties, including 0)."""
    continuous = rng.exponential(1.0, n)
    tied = rng.integers(0, 8, n) / 2.0
    return np.where(rng.random(n) < 0.5, continuous, tied)


# ----------------------------------------------------------------------------
# assertions
# ----------------------------------------------------------------------------


def assert_matches_reference(ranked, ref):
    assert len(ranked) == ref.n
    ranks = ranked.ranks()
    assert ranks.dtype == np.int64 and ranks.shape == ref.stored.shape
    np.testing.assert_array_equal(ranks, ref.ranks())
    stored = np.flatnonzero(ref.stored)
    np.testing.assert_array_equal(
        np.asarray(ranked[stored], dtype=np.float64), ref.priorities[stored].astype(np.float64)
    )
    if ref.n == 0:
        return
    probabilities = ranked.probabilities()
    assert probabilities.dtype == np.float64 and probabilities.shape == ref.stored.shape
    np.testing.assert_allclose(probabilities, ref.probabilities(), rtol=RTOL_REFERENCE, atol=0)
    assert abs(probabilities.sum() - 1.0) < 1e-12


def assert_valid_sample(ranked, ref, batch_size, rng, check_own_probabilities=True):
    """Each draw is a stored index whose reference probability equals the returned one (so its
    rank is exactly the rank that was drawn), ranks are non-decreasing, and the rank of draw j
    has a probability interval meeting segment [j, j+1) / B."""
    indices, probabilities = ranked.sample(batch_size, rng)
    assert indices.dtype == np.int64 and indices.shape == (batch_size,)
    assert probabilities.dtype == np.float64 and probabilities.shape == (batch_size,)
    assert np.all(ref.stored[indices]), "drew a never-stored index"
    np.testing.assert_allclose(
        probabilities, ref.probabilities()[indices], rtol=RTOL_REFERENCE, atol=0
    )
    if check_own_probabilities:
        np.testing.assert_allclose(
            probabilities, ranked.probabilities()[indices], rtol=1e-12, atol=0
        )
    ranks = ref.ranks()[indices]
    assert np.all(np.diff(ranks) >= 0), "ranks of stratified draws must be non-decreasing"
    cumulative = np.concatenate([[0.0], np.cumsum(ref.rank_probabilities())])
    j = np.arange(batch_size)
    assert np.all(cumulative[ranks - 1] <= (j + 1) / batch_size + SEGMENT_TOL)
    assert np.all(cumulative[ranks] >= j / batch_size - SEGMENT_TOL)
    return indices


def build(capacity, alpha, indices, priorities):
    ranked, ref = RankedPriorities(capacity, alpha), Reference(capacity, alpha)
    ranked.update(indices, priorities)
    ref.update(indices, priorities)
    return ranked, ref


# ----------------------------------------------------------------------------
# against the reference
# ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    "capacity, alpha", [(1, 0.7), (3, 0.0), (64, 0.5), (1000, 1.3), (1025, 0.7)]
)
def test_random_update_sequences_match_reference(capacity, alpha):
    rng = np.random.default_rng(capacity)
    ranked, ref = RankedPriorities(capacity, alpha), Reference(capacity, alpha)
    assert ranked.capacity == capacity and ranked.alpha == alpha
    for _ in range(25):
        n = int(rng.integers(1, capacity // 4 + 2))
        indices = rng.integers(0, capacity, n)
        priorities = random_priorities(rng, n)
        ranked.update(indices, priorities)
        ref.update(indices, priorities)
        assert_matches_reference(ranked, ref)
        assert_valid_sample(ranked, ref, int(rng.integers(1, 300)), rng)


@st.composite
def update_sequences(draw):
    capacity = draw(st.integers(1, 40))
    priority = st.one_of(
        st.sampled_from([0.0, 1.0, 2.0, 1.0 + 1e-9]),  # 1 + 1e-9 ties with 1.0 in float32
        st.floats(0.0, 1e6),
    )
    batch = st.lists(
        st.tuples(st.integers(0, capacity - 1), priority), min_size=1, max_size=2 * capacity
    )
    return capacity, draw(st.lists(batch, min_size=1, max_size=5))


@PROPERTY_SETTINGS
@given(
    update_sequences(),
    st.floats(0.0, 3.0),
    st.integers(1, 50),
    st.integers(0, 2**32 - 1),
    # None is the default; a small value puts rebuilds between, and stale entries across, these
    # short sequences
    st.one_of(st.none(), st.integers(1, 12)),
)
def test_property_updates_and_samples(case, alpha, batch_size, seed, rebuild_every):
    capacity, batches = case
    rng = np.random.default_rng(seed)
    ranked = RankedPriorities(capacity, alpha, rebuild_every=rebuild_every)
    ref = Reference(capacity, alpha)
    for batch in batches:
        indices, priorities = zip(*batch)
        ranked.update(list(indices), list(priorities))
        ref.update(indices, priorities)
        assert_matches_reference(ranked, ref)
        assert_valid_sample(ranked, ref, batch_size, rng)


@PROPERTY_SETTINGS
@given(
    st.integers(1, 600),
    st.integers(1, 40),
    st.integers(1, 600),
    st.floats(0.0, 2.0),
    st.integers(0, 2**32 - 1),
)
def test_property_long_numpy_update_sequences(capacity, n_steps, max_batch, alpha, seed):
    # longer sequences than the list strategy above, so that buffered changes pile up
    rng = np.random.default_rng(seed)
    ranked, ref = RankedPriorities(capacity, alpha), Reference(capacity, alpha)
    for _ in range(n_steps):
        n = int(rng.integers(1, max_batch + 1))
        indices = rng.integers(0, capacity, n)
        priorities = random_priorities(rng, n)
        ranked.update(indices, priorities)
        ref.update(indices, priorities)
        assert_valid_sample(
            ranked, ref, int(rng.integers(1, 64)), rng, check_own_probabilities=False
        )
    assert_matches_reference(ranked, ref)


def test_rebuild_schedule_never_changes_a_draw():
    # The order is exact with or without rebuilds, so from the same seed every schedule must draw
    # exactly the same indices with exactly the same probabilities.
    capacity, batch_size = 3000, 64
    schedules = [1, 7, 200, None, 10**9]  # None: the default
    structures = [RankedPriorities(capacity, 0.7, rebuild_every=r) for r in schedules]
    rngs = [np.random.default_rng(12) for _ in schedules]
    data = np.random.default_rng(13)
    rebuilt = [0] * len(schedules)
    for _ in range(150):
        indices = data.integers(0, capacity, int(data.integers(1, 100)))
        priorities = random_priorities(data, indices.size)
        draws = []
        for k, (ranked, rng) in enumerate(zip(structures, rngs)):
            ranked.update(indices, priorities)
            rebuilt[k] += ranked.n_log == 0  # a rebuild empties the log
            draws.append(ranked.sample(batch_size, rng))
        for drawn, probabilities in draws[1:]:
            np.testing.assert_array_equal(drawn, draws[0][0])
            np.testing.assert_array_equal(probabilities, draws[0][1])
    assert rebuilt[0] > 100 and 0 < rebuilt[1] < rebuilt[0] and rebuilt[-1] == 0, rebuilt


# ----------------------------------------------------------------------------
# interleaved sampling and updating, long enough for many rebuilds
# ----------------------------------------------------------------------------


def test_interleaved_sample_and_update_over_many_steps():
    capacity, alpha, batch_size = 5000, 0.6, 32
    rng = np.random.default_rng(10)
    new_indices = iter(rng.permutation(capacity))
    first = np.array([next(new_indices) for _ in range(1000)])
    ranked, ref = build(capacity, alpha, first, random_priorities(rng, first.size))
    for step in range(1, 2001):
        indices = assert_valid_sample(ranked, ref, batch_size, rng, check_own_probabilities=False)
        # the sampled ones get new priorities and two never-seen indices are added
        added = np.array([next(new_indices), next(new_indices)])
        update = np.concatenate([indices, added])
        priorities = random_priorities(rng, update.size)
        ranked.update(update, priorities)
        ref.update(update, priorities)
        if step % 250 == 0:
            assert_matches_reference(ranked, ref)
            # a big sample reads ranks all along the order, each checked exactly
            assert_valid_sample(ranked, ref, 2000, rng)
    assert len(ranked) == capacity


def test_interleaved_with_batches_of_very_different_sizes():
    capacity, alpha = 5000, 0.8
    rng = np.random.default_rng(11)
    ranked, ref = RankedPriorities(capacity, alpha), Reference(capacity, alpha)
    for _ in range(60):
        n = int(rng.choice([1, 7, 100, 700, 4000]))
        indices = rng.integers(0, capacity, n)
        priorities = random_priorities(rng, n)
        ranked.update(indices, priorities)
        ref.update(indices, priorities)
        assert_valid_sample(ranked, ref, 1000, rng, check_own_probabilities=False)
    assert_matches_reference(ranked, ref)


# ----------------------------------------------------------------------------
# the incremental path: _select and _sample_ranked, read straight from the internal arrays
# ----------------------------------------------------------------------------
# ranks() and probabilities() sort all keys afresh; sample() does not. It answers each rank from
# the snapshot, its stale positions and the log, merged at query time (_select). These tests ask
# _select for every position and compare with a full sort of the reference, after every update,
# with rebuilds after every update (1), every few (2, 3, 7) and never (10**9: one long log).

REBUILD_SCHEDULES = [1, 2, 3, 7, 10**9]


def in_use(ranked):
    """stale, log and log_pos as far as they are in use, as _sample_ranked slices them."""
    n_stale, n_log = ranked.n_stale, ranked.n_log
    return ranked.stale[:n_stale], ranked.log[:n_log], ranked.log_pos[:n_log]


def select(ranked, positions):
    stale, log, log_pos = in_use(ranked)
    return _select(ranked.snapshot, stale, log, log_pos, np.asarray(positions, dtype=np.int64))


def assert_incremental_state(ranked, ref):
    """_select at every position 0..count-1 is the order of a full sort (float32 priority
    descending, index ascending), and the snapshot, stale positions and log that it merges are
    what they should be."""
    order = ref.order()
    assert len(ranked) == ref.n
    positions = np.arange(ref.n)
    np.testing.assert_array_equal(select(ranked, positions), order)
    # each position is answered on its own, in any order, not by a sweep along the batch
    np.testing.assert_array_equal(select(ranked, positions[::-1]), order[::-1])
    stale, log, log_pos = in_use(ranked)
    snapshot = ranked.snapshot
    for name, keys in (("snapshot", snapshot), ("stale", stale), ("log", log)):
        assert np.all(np.diff(keys) > 0), f"{name} must be strictly increasing"
    np.testing.assert_array_equal(log_pos, np.searchsorted(snapshot, log))
    # the current keys are exactly the snapshot's current entries plus the log
    current = np.sort(np.concatenate([np.delete(snapshot, stale), log]))
    np.testing.assert_array_equal(current, np.sort(ranked.keys[ref.stored]))
    assert np.all(ranked.keys[~ref.stored] == NOT_STORED)
    # the log holds the indices changed since the rebuild; their snapshot entries are stale
    changed = np.sort(log & INDEX_BITS)
    np.testing.assert_array_equal(np.flatnonzero(ranked.in_log), changed)
    np.testing.assert_array_equal(
        np.sort(snapshot[stale] & INDEX_BITS), np.intersect1d(changed, snapshot & INDEX_BITS)
    )
    assert ranked.n_log <= ranked.rebuild_every, "the log must be merged once it grows past that"


def apply(ranked, ref, indices, priorities):
    ranked.update(indices, priorities)
    ref.update(indices, priorities)
    assert_incremental_state(ranked, ref)


@PROPERTY_SETTINGS
@given(update_sequences(), st.sampled_from(REBUILD_SCHEDULES + [None]))
def test_property_select_at_every_position_matches_a_full_sort(case, rebuild_every):
    capacity, batches = case
    ranked = RankedPriorities(capacity, 0.7, rebuild_every=rebuild_every)
    ref = Reference(capacity, 0.7)
    for batch in batches:
        indices, priorities = zip(*batch)
        apply(ranked, ref, list(indices), list(priorities))


@pytest.mark.parametrize("rebuild_every", REBUILD_SCHEDULES + [200, None])
def test_select_at_every_position_over_long_random_sequences(rebuild_every):
    capacity = 3000
    rng = np.random.default_rng(20)
    ranked = RankedPriorities(capacity, 0.7, rebuild_every=rebuild_every)
    ref = Reference(capacity, 0.7)
    for _ in range(40):
        n = int(rng.choice([1, 5, 32, 300]))
        indices = rng.integers(0, capacity, n)
        apply(ranked, ref, indices, random_priorities(rng, n))


HAND_MADE = {
    "repeated indices in one update": [
        ([3, 3, 1, 3, 0, 1], [2.0, 5.0, 5.0, 1.0, 0.0, 2.0]),
        ([1, 1, 1], [7.0, 0.0, 3.0]),
        ([0, 3, 0, 3, 2], [4.0, 4.0, 1.0, 6.0, 6.0]),
    ],
    "ties": [
        ([4, 2, 6, 0], [1.0, 1.0, 1.0, 1.0]),
        ([5, 1], [1.0, 1.0 + 1e-10]),  # equal in float32
        ([2, 6], [2.0, 2.0]),  # two ties leave the tied group for a new one
        ([0, 4, 6], [2.0, 1.0, 1.0]),
    ],
    "one index again and again": [([0, 1, 2, 3, 4], [5.0, 4.0, 3.0, 2.0, 1.0])]
    + [([2], [p]) for p in (9.0, 0.0, 3.0, 3.0, 4.0, 2.0, 5.0, 1.0, 1.0, 6.0, 0.0, 3.5)],
    "new indices one at a time": [([i], [float(i % 3)]) for i in (6, 0, 3, 7, 1, 5, 2, 4)],
    "zero priorities": [
        ([0, 1, 2], [0.0, 0.0, 0.0]),
        ([1], [0.5]),
        ([3, 1], [0.0, 0.0]),
        ([2, 0], [1e-30, 0.0]),
        ([0, 1, 2, 3], [0.0, 0.0, 0.0, 0.0]),
    ],
}


@pytest.mark.parametrize("rebuild_every", REBUILD_SCHEDULES)
@pytest.mark.parametrize("case", HAND_MADE)
def test_select_at_every_position_hand_made(case, rebuild_every):
    ranked, ref = RankedPriorities(8, 0.7, rebuild_every), Reference(8, 0.7)
    for indices, priorities in HAND_MADE[case]:
        apply(ranked, ref, indices, priorities)


@pytest.mark.parametrize("rebuild_every", [1, 2, 3, 7])
def test_rebuild_exactly_when_the_log_grows_past_rebuild_every(rebuild_every):
    ranked, ref = RankedPriorities(50, 0.7, rebuild_every), Reference(50, 0.7)
    # one new index per update: a log of rebuild_every entries waits, one more is merged
    for i in range(3 * (rebuild_every + 1)):
        apply(ranked, ref, [i], [float(i % 4)])
        assert ranked.n_log == (i + 1) % (rebuild_every + 1)
    # changes to an index already in the log replace its entry: the log does not grow
    apply(ranked, ref, list(range(rebuild_every)), [0.5] * rebuild_every)
    assert ranked.n_log == rebuild_every and ranked.n_stale == rebuild_every
    apply(ranked, ref, [0, 0], [3.0, 0.25])
    assert ranked.n_log == rebuild_every
    apply(ranked, ref, [rebuild_every], [9.0])  # one entry more: merged into the snapshot
    assert ranked.n_log == ranked.n_stale == 0 and ranked.snapshot.size == ref.n
    # a single update that passes rebuild_every at once is merged at once
    apply(ranked, ref, np.arange(20, 21 + rebuild_every), np.linspace(0, 1, rebuild_every + 1))
    assert ranked.n_log == 0


def sample_ranked(ranked, uniforms):
    return _sample_ranked(
        ranked.cumulative, ranked.count, ranked.alpha, ranked.snapshot, ranked.stale,
        ranked.n_stale, ranked.log, ranked.log_pos, ranked.n_log, np.asarray(uniforms),
    )  # fmt: skip


def rank_weights(ref):
    """Unnormalised weight of rank 1..n and the edges of their intervals on [0, Z]."""
    weights = np.arange(1, ref.n + 1, dtype=np.float64) ** -ref.alpha
    return weights, np.concatenate([[0.0], np.cumsum(weights)])


@pytest.mark.parametrize("rebuild_every", REBUILD_SCHEDULES)
def test_sample_ranked_draws_the_index_at_the_drawn_rank(rebuild_every):
    # one draw (B = 1) at the middle of each rank's interval, far from rounding at its edges
    rng = np.random.default_rng(21)
    ranked, ref = RankedPriorities(60, 0.7, rebuild_every), Reference(60, 0.7)
    for _ in range(15):
        indices = rng.integers(0, 60, 8)
        apply(ranked, ref, indices, random_priorities(rng, 8))
        weights, edges = rank_weights(ref)
        order = ref.order()
        for position in range(ref.n):
            middle = 0.5 * (edges[position] + edges[position + 1])
            drawn, probability = sample_ranked(ranked, [middle / edges[-1]])
            assert drawn.tolist() == [order[position]]
            np.testing.assert_allclose(probability, weights[position] / edges[-1], rtol=1e-12)


@pytest.mark.parametrize("rebuild_every", REBUILD_SCHEDULES)
def test_sample_probabilities_are_the_rank_formula_at_the_true_rank(rebuild_every):
    # sample() against the stratified draws worked out from the reference: draw j at
    # (j + u_j) / B of Z falls in the interval of one rank, and that rank's index is drawn with
    # probability rank^-alpha / Z
    rng = np.random.default_rng(22)
    ranked, ref = RankedPriorities(500, 0.6, rebuild_every), Reference(500, 0.6)
    for step in range(30):
        indices = rng.integers(0, 500, 40)
        apply(ranked, ref, indices, random_priorities(rng, 40))
        weights, edges = rank_weights(ref)
        batch_size, seed = int(rng.integers(1, 700)), int(rng.integers(2**32))
        drawn, probabilities = ranked.sample(batch_size, np.random.default_rng(seed))
        uniforms = np.random.default_rng(seed).random(batch_size)
        values = (np.arange(batch_size) + uniforms) * edges[-1] / batch_size
        expected = np.minimum(np.searchsorted(edges, values, side="right") - 1, ref.n - 1)
        clear = np.min(np.abs(values[:, None] - edges[None, :]), axis=1) > 1e-12 * edges[-1]
        np.testing.assert_array_equal(drawn[clear], ref.order()[expected[clear]])
        true_ranks = ref.ranks()[drawn]
        np.testing.assert_allclose(probabilities, weights[true_ranks - 1] / edges[-1], rtol=1e-12)


# ----------------------------------------------------------------------------
# sampling frequencies
# ----------------------------------------------------------------------------

STORED = np.array([0, 2, 3, 5, 7, 8, 10, 11])  # 8 of 12 indices: a partly filled buffer


@pytest.mark.parametrize("alpha", [0.0, 0.7, 1.5])
def test_sample_frequencies_per_segment_match_rank_probabilities(alpha):
    rng = np.random.default_rng(12)
    ranked, ref = build(12, alpha, STORED, [0.5, 2.0, 2.0, 0.0, 9.0, 1.0, 3.0, 2.0])
    batch_size, n_calls = 3, 8000
    draws = np.stack([ranked.sample(batch_size, rng)[0] for _ in range(n_calls)])
    assert np.all(np.isin(draws, STORED)), "never-stored indices must never be drawn"
    ranks = ref.ranks()[draws] - 1  # 0-based ranks of every draw
    per_segment = slice_probabilities(ref.rank_probabilities(), batch_size)
    for j in range(batch_size):
        counts = np.bincount(ranks[:, j], minlength=ref.n)
        assert_frequencies(counts, per_segment[j], P_THRESHOLD / batch_size)
    assert_frequencies(np.bincount(draws.ravel(), minlength=12), ranked.probabilities())


def test_sample_pooled_frequencies_match_probabilities():
    rng = np.random.default_rng(13)
    ranked, ref = build(12, 0.7, STORED, rng.uniform(0, 1, STORED.size))
    probabilities = ranked.probabilities()
    assert np.all(probabilities[np.setdiff1d(np.arange(12), STORED)] == 0.0)
    draws = np.concatenate([ranked.sample(b, rng)[0] for b in (1, 7, 50_001, 30_000)])
    assert_frequencies(np.bincount(draws, minlength=12), probabilities)


def test_alpha_zero_is_uniform():
    rng = np.random.default_rng(14)
    ranked, ref = build(12, 0.0, STORED, rng.uniform(0, 1, STORED.size))
    expected = np.where(ref.stored, 1.0 / STORED.size, 0.0)
    np.testing.assert_allclose(ranked.probabilities(), expected, rtol=1e-12, atol=0)
    indices, probabilities = ranked.sample(1000, rng)
    np.testing.assert_allclose(probabilities, 1.0 / STORED.size, rtol=1e-12)
    draws = np.concatenate([ranked.sample(b, rng)[0] for b in (3, 40_001)])
    assert_frequencies(np.bincount(draws, minlength=12), expected)


def test_probabilities_follow_the_rank_formula():
    alpha, n = 0.7, 8
    ranked, _ = build(
        n, alpha, np.arange(n), np.arange(n, dtype=np.float64)
    )  # index n-1 has rank 1
    weights = np.arange(1, n + 1, dtype=np.float64) ** -alpha
    np.testing.assert_allclose(
        ranked.probabilities()[::-1], weights / weights.sum(), rtol=RTOL_REFERENCE
    )


# ----------------------------------------------------------------------------
# ties, rounding, duplicates, partial fill
# ----------------------------------------------------------------------------


def test_ties_are_ordered_by_index():
    ranked, ref = build(10, 0.5, [5, 2, 7, 0, 9], [1.0, 1.0, 3.0, 1.0, 1.0])
    ranks = ranked.ranks()
    assert ranks[7] == 1
    np.testing.assert_array_equal(ranks[[0, 2, 5, 9]], [2, 3, 4, 5])
    assert_matches_reference(ranked, ref)


def test_priorities_equal_in_float32_are_ties():
    # 1 + 1e-10 > 1 in float64 but rounds to 1.0 in float32: the smaller index must come first
    ranked, ref = build(10, 0.5, [9, 2], [1.0 + 1e-10, 1.0])
    assert item(ranked[9]) == np.float32(1.0 + 1e-10) == 1.0
    assert ranked.ranks()[2] == 1 and ranked.ranks()[9] == 2
    assert_matches_reference(ranked, ref)


def test_stored_values_are_float32_rounded():
    values = np.array([0.1, 1.0 / 3.0, 123.456789, 1e-30])
    ranked, _ = build(4, 0.5, np.arange(4), values)
    np.testing.assert_array_equal(
        np.asarray(ranked[np.arange(4)], dtype=np.float64),
        values.astype(np.float32).astype(np.float64),
    )


def test_zero_priority_is_still_stored_and_sampled():
    rng = np.random.default_rng(15)
    ranked, ref = build(5, 1.0, [1, 3], [0.0, 2.0])
    assert len(ranked) == 2 and ranked.ranks()[1] == 2 and ranked.ranks()[3] == 1
    assert ranked.probabilities()[1] > 0
    draws = ranked.sample(30_000, rng)[0]
    assert_frequencies(np.bincount(draws, minlength=5), ref.probabilities())


def test_duplicate_indices_last_write_wins():
    ranked, ref = build(6, 0.5, [4, 4, 1, 4], [1.0, 9.0, 5.0, 2.0])
    assert len(ranked) == 2
    assert item(ranked[4]) == 2.0
    assert ranked.ranks()[1] == 1 and ranked.ranks()[4] == 2
    assert_matches_reference(ranked, ref)
    rng = np.random.default_rng(16)
    for _ in range(20):
        indices = rng.integers(0, 6, 30)
        priorities = rng.uniform(0, 3, 30)
        ranked.update(indices, priorities)
        ref.update(indices, priorities)
        assert_matches_reference(ranked, ref)


def test_partial_fill_never_samples_unstored_indices():
    rng = np.random.default_rng(17)
    capacity = 2000
    stored = rng.choice(capacity, 300, replace=False)
    ranked, ref = build(capacity, 0.7, stored, random_priorities(rng, stored.size))
    assert len(ranked) == 300
    ranks, probabilities = ranked.ranks(), ranked.probabilities()
    unstored = np.setdiff1d(np.arange(capacity), stored)
    assert np.all(ranks[unstored] == 0) and np.all(probabilities[unstored] == 0.0)
    np.testing.assert_array_equal(np.sort(ranks[stored]), np.arange(1, 301))
    for batch_size in (1, 64, 5000):
        indices = assert_valid_sample(ranked, ref, batch_size, rng)
        assert np.all(np.isin(indices, stored))


def test_scalar_update_and_item_access():
    ranked = RankedPriorities(4, 0.5)
    ranked.update(2, 1.5)
    ranked.update(np.int64(0), np.float64(3.0))
    assert len(ranked) == 2
    assert item(ranked[2]) == 1.5 and item(ranked[0]) == 3.0
    np.testing.assert_array_equal(ranked.ranks(), [1, 0, 2, 0])


# ----------------------------------------------------------------------------
# bad inputs
# ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    "capacity, alpha", [(0, 0.5), (-1, 0.5), (4, -0.1), (4, np.nan), (4, np.inf)]
)
def test_bad_constructor_arguments_rejected(capacity, alpha):
    with pytest.raises(ValueError):
        RankedPriorities(capacity, alpha)


CAPACITY = 6
BAD_UPDATES = [
    ([0, 4], [1.0, -1.0], ValueError),  # 4 is not stored yet: it must not become stored
    ([0, 4], [1.0, -1e-300], ValueError),
    ([0, 4], [1.0, np.nan], ValueError),
    ([0, 4], [1.0, np.inf], ValueError),
    ([0, 4], [1.0, 1e39], ValueError),  # beyond float32, the precision of the keys
    (4, np.nan, ValueError),
    ([4, -1], [1.0, 1.0], IndexError),
    ([4, CAPACITY], [1.0, 1.0], IndexError),
    (CAPACITY, 1.0, IndexError),
    ([0, 4], [1.0], ValueError),
    ([4], [1.0, 2.0], ValueError),
]


@pytest.mark.parametrize("indices, priorities, error", BAD_UPDATES)
def test_rejected_update_changes_nothing(indices, priorities, error):
    ranked, ref = build(CAPACITY, 0.5, [0, 1, 2, 3], [3.0, 1.0, 2.0, 0.5])
    with pytest.raises(error):
        ranked.update(indices, priorities)
    assert_matches_reference(ranked, ref)
    assert ranked.ranks()[4] == 0
    # and later updates still work from the unchanged state
    ranked.update([4, 1], [5.0, 4.0])
    ref.update([4, 1], [5.0, 4.0])
    assert_matches_reference(ranked, ref)
    assert_valid_sample(ranked, ref, 5, np.random.default_rng(0))


@pytest.mark.parametrize("indices", [CAPACITY, -1, [0, CAPACITY], np.array([0.0, 1.0])])
def test_item_access_rejects_indices_outside_the_capacity(indices):
    ranked, _ = build(CAPACITY, 0.5, [0, 1, 2, 3], [3.0, 1.0, 2.0, 0.5])
    with pytest.raises(IndexError):
        ranked[indices]


def test_sample_on_empty_structure_rejected():
    ranked = RankedPriorities(4, 0.5)
    assert len(ranked) == 0
    np.testing.assert_array_equal(ranked.ranks(), np.zeros(4, dtype=np.int64))
    with pytest.raises(ValueError):
        ranked.sample(1, np.random.default_rng(0))


ERROR_MESSAGES = [
    ([4, CAPACITY], [1.0, 1.0], IndexError, r"^indices must lie in \[0, 6\)$"),
    ([4, -1], [-1.0, 1.0], IndexError, r"^indices must lie in \[0, 6\)$"),  # indices come first
    ([0, 4], [1.0, -1.0], ValueError, "^priorities must be finite and non-negative$"),
    ([0, 4], [1.0, 1e39], ValueError, r"^priorities must be at most 3\.40282e\+38$"),
    # whichever bad priority comes first
    ([0, 4], [-1.0, 1e39], ValueError, "^priorities must be finite and non-negative$"),
    ([0, 4], [1e39, np.nan], ValueError, r"^priorities must be at most 3\.40282e\+38$"),
    (np.array([0.0]), [1.0], TypeError, "^indices must be integers, got dtype float64$"),
    ([0, 1], [1.0], ValueError, r"^indices and priorities must be 1-D of the same length"),
]


@pytest.mark.parametrize("indices, priorities, error, message", ERROR_MESSAGES)
def test_rejected_update_says_why(indices, priorities, error, message):
    ranked, ref = build(CAPACITY, 0.5, [0, 1, 2, 3], [3.0, 1.0, 2.0, 0.5])
    with pytest.raises(error, match=message):
        ranked.update(indices, priorities)
    assert_incremental_state(ranked, ref)


def test_largest_float32_is_accepted():
    largest = float(np.finfo(np.float32).max)
    ranked, ref = build(CAPACITY, 0.5, [0, 1, 2], [1.0, largest, 0.0])
    assert item(ranked[1]) == largest and ranked.ranks()[1] == 1
    assert_incremental_state(ranked, ref)


def test_negative_zero_is_a_zero_priority():
    # -0.0 passes the check (it is not below 0) and must rank as 0.0 does: ties by index
    ranked, ref = build(6, 0.5, [4, 1, 2], [-0.0, 0.0, 1.0])
    np.testing.assert_array_equal(ranked.ranks(), [0, 2, 1, 0, 3, 0])
    assert item(ranked[4]) == 0.0
    assert_incremental_state(ranked, ref)


def test_sample_ranked_at_rank_boundaries_takes_the_next_rank():
    # alpha = 0: every rank weighs 1, so Z = n and the boundaries k / n * Z = k are exact.
    # Rank k + 1 (position k) covers [k, k + 1): a draw exactly at k is position k, not k - 1.
    ranked, ref = build(8, 0.0, np.arange(5), [3.0, 1.0, 4.0, 1.0, 5.0])
    order = ref.order()
    for position in range(5):
        drawn, probability = sample_ranked(ranked, [position / 5])
        assert drawn.tolist() == [order[position]] and probability.tolist() == [0.2]


def test_sample_ranked_draw_rounded_up_to_the_total_takes_the_last_rank():
    # (j + u) * (Z / B) can round up to Z for u just below 1; u = 1 stands in for that draw
    ranked, ref = build(8, 0.7, np.arange(6), [3.0, 1.0, 4.0, 1.0, 5.0, 9.0])
    weights, edges = rank_weights(ref)
    for batch_size in (1, 3):
        uniforms = np.ones(batch_size)
        drawn, probabilities = sample_ranked(ranked, uniforms)
        assert drawn[-1] == ref.order()[-1]
        np.testing.assert_allclose(probabilities[-1], weights[-1] / edges[-1], rtol=1e-12)


@pytest.mark.parametrize("extra", [-1, 0, 1, 2, 200])
def test_log_arrays_grow_to_hold_any_update(extra):
    # the log and stale arrays start with room for rebuild_every + 64 entries; an update needing
    # one slot more than there is must grow them first
    capacity, rebuild_every = 2000, 100
    ranked = RankedPriorities(capacity, 0.7, rebuild_every=rebuild_every)
    ref = Reference(capacity, 0.7)
    rng = np.random.default_rng(23)
    for start in range(0, 1010, 101):  # a snapshot of 1010, rebuilt after each update
        apply(ranked, ref, np.arange(start, start + 101), random_priorities(rng, 101))
    room = ranked.log.size
    assert room == rebuild_every + 64
    apply(ranked, ref, np.arange(50), random_priorities(rng, 50))  # 50 in the log, all stale
    n = room - 50 + extra
    indices = rng.permutation(capacity)[:n]  # old and new indices
    apply(ranked, ref, indices, random_priorities(rng, n))
    assert (ranked.log.size > room) == (extra > 0)


def test_empty_update_changes_nothing():
    ranked, ref = build(CAPACITY, 0.5, [0, 1, 2, 3], [3.0, 1.0, 2.0, 0.5])
    ranked.update([], [])
    ranked.update(np.array([], dtype=np.int64), np.array([]))
    assert_matches_reference(ranked, ref)
    assert_incremental_state(ranked, ref)
