"""Tests for sumtree.SumTree against a brute-force numpy reference (cumsum + searchsorted)."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from sumtree import SumTree
from reference import assert_frequencies, item, last_write_wins, slice_probabilities

P_THRESHOLD = 1e-3
# Rounding slack for prefix sums: the tree adds in a different order than np.cumsum.
RTOL = 1e-12
PROPERTY_SETTINGS = settings(max_examples=80, deadline=None, derandomize=True)


# ----------------------------------------------------------------------------
# brute-force reference
# ----------------------------------------------------------------------------


def apply_update(leaves, indices, priorities):
    idx, pri = last_write_wins(indices, priorities)
    leaves[idx] = pri


def prefixes(leaves):
    """prefix[i] = sum of leaves < i, for i = 0..capacity."""
    return np.concatenate([[0.0], np.cumsum(leaves)])


def reference_find(leaves, values):
    found = np.searchsorted(np.cumsum(leaves), values, side="right")
    # v == total (or past it by rounding): the last leaf with positive priority
    return np.minimum(found, np.flatnonzero(leaves > 0)[-1])


def smallest_power_of_two(n):
    return 1 << (n - 1).bit_length()


def random_priorities(rng, n):
    """Exact zeros, small integers and values spanning 1e-8..1e8, in equal parts."""
    kind = rng.integers(0, 3, n)
    integers = rng.integers(1, 10, n).astype(np.float64)
    wide = 10.0 ** rng.uniform(-8, 8, n)
    return np.select([kind == 0, kind == 1], [np.zeros(n), integers], wide)


def filled_tree(leaves):
    tree = SumTree(len(leaves))
    tree.update(np.arange(len(leaves)), leaves)
    return tree


# ----------------------------------------------------------------------------
# assertions
# ----------------------------------------------------------------------------


def assert_tree_consistent(tree, leaves):
    """Leaves, heap layout, exact parent sums and total all agree with the reference leaves."""
    capacity = len(leaves)
    assert tree.capacity == capacity
    heap = tree.tree
    assert isinstance(heap, np.ndarray) and heap.dtype == np.float64
    size = heap.size // 2
    assert heap.size == 2 * size and size == smallest_power_of_two(capacity)
    np.testing.assert_array_equal(heap[size : size + capacity], leaves)
    assert np.all(heap[size + capacity :] == 0.0), "padding leaves must stay 0"
    parents = np.arange(1, size)
    # exact: parents are recomputed as left + right, never patched with deltas
    np.testing.assert_array_equal(heap[parents], heap[2 * parents] + heap[2 * parents + 1])
    np.testing.assert_array_equal(np.asarray(tree[np.arange(capacity)]), leaves)
    assert tree.total == heap[1]
    assert np.isclose(tree.total, leaves.sum(), rtol=RTOL, atol=0.0)


def assert_valid_find(leaves, values, found):
    """Each found leaf is in range, positive, and its interval [prefix, prefix + p) holds v
    up to rounding; away from interval boundaries it is exactly the searchsorted answer."""
    values = np.asarray(values, dtype=np.float64)
    found = np.asarray(found)
    assert found.dtype == np.int64
    assert found.shape == values.shape
    assert np.all((found >= 0) & (found < len(leaves)))
    assert np.all(leaves[found] > 0), f"zero-priority leaf returned: {found[leaves[found] == 0]}"
    prefix = prefixes(leaves)
    tol = RTOL * prefix[-1]
    assert np.all(prefix[found] - tol <= values)
    assert np.all(values <= prefix[found + 1] + tol)
    pos = np.clip(np.searchsorted(prefix, values), 1, len(prefix) - 1)
    distance = np.minimum(np.abs(values - prefix[pos - 1]), np.abs(prefix[pos] - values))
    clear = distance > tol
    np.testing.assert_array_equal(found[clear], reference_find(leaves, values[clear]))


def assert_stratified(leaves, total, drawn, batch_size):
    """Draw j comes from a positive leaf whose interval meets slice [j, j+1) * total / B."""
    drawn = np.asarray(drawn)
    assert drawn.dtype == np.int64
    assert drawn.shape == (batch_size,)
    assert np.all((drawn >= 0) & (drawn < len(leaves)))
    assert np.all(leaves[drawn] > 0)
    assert np.all(np.diff(drawn) >= 0), "stratified draws must be non-decreasing"
    prefix = prefixes(leaves)
    tol = RTOL * prefix[-1]
    j = np.arange(batch_size)
    assert np.all(prefix[drawn] <= (j + 1) * total / batch_size + tol)
    assert np.all(prefix[drawn + 1] >= j * total / batch_size - tol)


def assert_sampling_distribution(sample, weights, batch_size, n_calls):
    """Per draw position j: frequencies match slice_probabilities; pooled: match weights / sum."""
    draws = np.stack([np.asarray(sample(batch_size)) for _ in range(n_calls)])
    n_items = len(weights)
    per_slice = slice_probabilities(weights, batch_size)
    for j in range(batch_size):
        counts = np.bincount(draws[:, j], minlength=n_items)
        assert_frequencies(counts, per_slice[j], P_THRESHOLD / batch_size)
    pooled = np.bincount(draws.ravel(), minlength=n_items)
    assert_frequencies(pooled, np.asarray(weights, dtype=np.float64))


# ----------------------------------------------------------------------------
# against the reference over random update sequences
# ----------------------------------------------------------------------------


@pytest.mark.parametrize("capacity", [1, 3, 1000, 1025])
def test_random_update_sequences_match_reference(capacity):
    rng = np.random.default_rng(capacity)
    tree, leaves = SumTree(capacity), np.zeros(capacity)
    for _ in range(30):
        n = int(rng.integers(1, 2 * capacity + 1))
        indices = rng.integers(0, capacity, n)
        priorities = random_priorities(rng, n)
        tree.update(indices, priorities)
        apply_update(leaves, indices, priorities)
        assert_tree_consistent(tree, leaves)
        if not leaves.any():
            continue
        total = tree.total
        values = np.concatenate([rng.uniform(0, total, 2000), [0.0, np.nextafter(total, 0), total]])
        assert_valid_find(leaves, values, tree.find(values))
        batch_size = int(rng.integers(1, 300))
        assert_stratified(leaves, total, tree.sample(batch_size, rng), batch_size)


@st.composite
def update_sequences(draw, priorities, max_capacity=70):
    capacity = draw(st.integers(1, max_capacity))
    batch = st.lists(
        st.tuples(st.integers(0, capacity - 1), priorities), min_size=1, max_size=2 * capacity
    )
    return capacity, draw(st.lists(batch, min_size=1, max_size=5))


MIXED_PRIORITIES = st.one_of(st.just(0.0), st.integers(1, 9).map(float), st.floats(1e-8, 1e8))


@PROPERTY_SETTINGS
@given(
    update_sequences(MIXED_PRIORITIES),
    st.lists(st.floats(0.0, 1.0), min_size=1, max_size=30),
    st.integers(1, 40),
    st.integers(0, 2**32 - 1),
)
def test_property_updates_queries_and_samples(case, fractions, batch_size, seed):
    capacity, batches = case
    rng = np.random.default_rng(seed)
    tree, leaves = SumTree(capacity), np.zeros(capacity)
    for batch in batches:
        indices, priorities = zip(*batch)
        tree.update(list(indices), list(priorities))
        apply_update(leaves, indices, priorities)
        assert_tree_consistent(tree, leaves)
        if not leaves.any():
            with pytest.raises(ValueError):
                tree.sample(batch_size, rng)
            continue
        total = tree.total
        values = np.concatenate([np.array(fractions) * total, [0.0, np.nextafter(total, 0), total]])
        assert_valid_find(leaves, values, tree.find(values))
        assert_stratified(leaves, total, tree.sample(batch_size, rng), batch_size)


@PROPERTY_SETTINGS
@given(update_sequences(st.integers(0, 9).map(float)))
def test_property_integer_priorities_exact_at_every_boundary(case):
    # small integers keep every sum exact, so boundaries must match searchsorted exactly
    capacity, batches = case
    tree, leaves = SumTree(capacity), np.zeros(capacity)
    for batch in batches:
        indices, priorities = zip(*batch)
        tree.update(list(indices), list(priorities))
        apply_update(leaves, indices, priorities)
        if not leaves.any():
            continue
        total = leaves.sum()
        assert tree.total == total
        prefix = prefixes(leaves)
        values = np.concatenate([prefix, prefix + 0.5, prefix - 0.5, [np.nextafter(total, 0)]])
        values = values[(values >= 0) & (values <= total)]
        np.testing.assert_array_equal(tree.find(values), reference_find(leaves, values))


# ----------------------------------------------------------------------------
# find: boundaries, total, rounding
# ----------------------------------------------------------------------------


def test_find_small_example_matches_intervals():
    leaves = np.array([1.0, 2.0, 3.0, 0.0])
    tree = filled_tree(leaves)
    values = np.array(
        [0.0, 0.5, np.nextafter(1.0, 0), 1.0, 2.9, 3.0, 5.5, np.nextafter(6.0, 0), 6.0]
    )
    found = tree.find(values)
    assert found.dtype == np.int64
    np.testing.assert_array_equal(found, reference_find(leaves, values))
    assert found[-1] == 2 and found[-2] == 2  # at and just below total: the last positive leaf


def test_find_at_and_just_below_total_returns_last_positive_leaf():
    rng = np.random.default_rng(1)
    for _ in range(300):
        capacity = int(rng.integers(1, 60))
        leaves = rng.uniform(0.01, 1.0, capacity) * (rng.random(capacity) < 0.6)
        if not leaves.any():
            continue
        tree = filled_tree(leaves)
        last_positive = np.flatnonzero(leaves)[-1]
        values = np.array([tree.total, np.nextafter(tree.total, 0)])
        np.testing.assert_array_equal(tree.find(values), [last_positive, last_positive])


def test_find_does_not_fall_into_trailing_zero_leaves_by_rounding():
    # 0.1 + 0.2 + 0.3 is not exact: a descent that subtracts left sums can end up past the
    # last positive leaf and must not land on the zero leaves behind it
    for leaves in (
        [0.1, 0.2, 0.3, 0.0],
        [0.1, 0.2, 0.3] + [0.0] * 13,
        [0.7, 0.1, 0.0, 0.0, 0.3, 0.0, 0.0],
    ):
        leaves = np.array(leaves)
        tree = filled_tree(leaves)
        total = tree.total
        values = np.concatenate(
            [np.linspace(0, total, 1001), np.nextafter(total, 0) - np.arange(20) * 1e-17]
        )
        values = values[(values >= 0) & (values <= total)]
        assert_valid_find(leaves, values, tree.find(values))
        assert tree.find(np.array([total]))[0] == np.flatnonzero(leaves)[-1]


def test_partially_filled_buffer():
    capacity, filled = 1024, 600
    rng = np.random.default_rng(2)
    leaves = np.zeros(capacity)
    leaves[:filled] = rng.uniform(0.1, 2.0, filled)
    tree = SumTree(capacity)
    tree.update(np.arange(filled), leaves[:filled])
    assert_tree_consistent(tree, leaves)
    values = np.concatenate(
        [rng.uniform(0, tree.total, 10_000), [np.nextafter(tree.total, 0), tree.total]]
    )
    found = tree.find(values)
    assert_valid_find(leaves, values, found)
    assert found.max() == filled - 1
    drawn = tree.sample(50_000, rng)
    assert_stratified(leaves, tree.total, drawn, 50_000)
    assert drawn.max() < filled


# ----------------------------------------------------------------------------
# sampling frequencies
# ----------------------------------------------------------------------------


@pytest.mark.parametrize("batch_size, n_calls", [(1, 12_000), (2, 8_000), (5, 4_000)])
def test_sample_frequencies_match_priorities(batch_size, n_calls):
    weights = np.array([1.0, 2.0, 3.0, 0.0])  # -> [1/6, 2/6, 3/6, 0]
    tree = filled_tree(weights)
    rng = np.random.default_rng(batch_size)
    assert_sampling_distribution(lambda b: tree.sample(b, rng), weights, batch_size, n_calls)


def test_sample_large_batches_match_random_priorities():
    rng = np.random.default_rng(3)
    weights = rng.uniform(0.5, 3.0, 50) * (rng.random(50) < 0.7)
    tree = filled_tree(weights)
    draws = np.concatenate([tree.sample(b, rng) for b in (100_003, 7, 65_536)])
    assert_frequencies(np.bincount(draws, minlength=50), weights)


def test_sample_equal_priorities_one_leaf_per_slice():
    tree = filled_tree(np.ones(8))
    rng = np.random.default_rng(4)
    for _ in range(50):
        np.testing.assert_array_equal(tree.sample(8, rng), np.arange(8))
        assert np.all(tree.sample(4, rng) // 2 == np.arange(4))


# ----------------------------------------------------------------------------
# priorities spanning 1e-8 .. 1e8
# ----------------------------------------------------------------------------


def test_tiny_priorities_found_at_their_prefix():
    rng = np.random.default_rng(5)
    # ascending, so the prefix in front of each tiny leaf is itself tiny and resolvable
    leaves = np.sort(10.0 ** rng.uniform(-8, 8, 64))
    leaves[[0, -1]] = 1e-8, 1e8
    tree = filled_tree(leaves)
    prefix = prefixes(leaves)[:-1]
    for fraction in (0.01, 0.5, 0.99):
        np.testing.assert_array_equal(tree.find(prefix + fraction * leaves), np.arange(64))


def test_tiny_leaf_next_to_huge_leaf():
    tree = filled_tree(np.array([1e8, 1e-8]))
    assert tree.find(np.array([tree.total]))[0] == 1
    assert tree.find(np.array([np.nextafter(1e8, 0)]))[0] == 0
    tree = filled_tree(np.array([1e-8, 1e8]))
    np.testing.assert_array_equal(
        tree.find(np.array([0.0, 0.5e-8, np.nextafter(1e-8, 0), 1e-8])), [0, 0, 0, 1]
    )


def test_wide_range_random_order_matches_reference():
    rng = np.random.default_rng(6)
    leaves = 10.0 ** rng.uniform(-8, 8, 1000)
    tree = filled_tree(leaves)
    assert_tree_consistent(tree, leaves)
    values = np.concatenate(
        [rng.uniform(0, tree.total, 10_000), [np.nextafter(tree.total, 0), tree.total]]
    )
    assert_valid_find(leaves, values, tree.find(values))


@pytest.mark.parametrize("scale", [1e-8, 1.0, 1e8])
def test_small_priorities_sampled_at_right_rate_after_huge_ones_are_removed(scale):
    # the 1e8 leaves pass through the same parents; with delta updates their removal would
    # leave rounding garbage far larger than the 1e-8 leaves
    weights = scale * np.array([1.0, 2.0, 3.0, 4.0])
    tree = SumTree(8)
    tree.update(np.arange(8), np.concatenate([weights, np.full(4, 1e8)]))
    tree.update(np.arange(4, 8), np.zeros(4))
    assert_tree_consistent(tree, np.concatenate([weights, np.zeros(4)]))
    assert tree.tree[3] == 0.0
    rng = np.random.default_rng(7)
    assert_sampling_distribution(
        lambda b: tree.sample(b, rng), np.concatenate([weights, np.zeros(4)]), 3, 6_000
    )


# ----------------------------------------------------------------------------
# exactness after many updates
# ----------------------------------------------------------------------------


def test_parents_exact_after_a_million_updates():
    capacity = 1000  # heap of 1024 leaves: node 3 covers leaves 512..1023
    rng = np.random.default_rng(8)
    tree, leaves = SumTree(capacity), np.zeros(capacity)
    for step in range(1000):
        high = capacity if step < 900 else 512  # the last batches leave 512..999 alone ...
        indices = rng.integers(0, high, 1000)
        priorities = 10.0 ** rng.uniform(-8, 8, 1000) * (rng.random(1000) < 0.9)
        tree.update(indices, priorities)
        apply_update(leaves, indices, priorities)
    tree.update(np.arange(512, capacity), np.zeros(capacity - 512))  # ... then zero them
    leaves[512:] = 0.0
    assert_tree_consistent(tree, leaves)
    assert tree.tree[3] == 0.0, "an all-zero subtree must sum to exactly 0"
    assert tree.total == tree.tree[2]


# ----------------------------------------------------------------------------
# duplicates and scalars
# ----------------------------------------------------------------------------


def test_duplicate_indices_last_write_wins():
    tree = SumTree(4)
    tree.update([1, 1, 2, 1], [5.0, 7.0, 3.0, 9.0])
    assert_tree_consistent(tree, np.array([0.0, 9.0, 3.0, 0.0]))
    tree.update([2, 2], [4.0, 0.0])  # last write is a zero
    assert_tree_consistent(tree, np.array([0.0, 9.0, 0.0, 0.0]))


def test_duplicate_indices_in_large_random_batches():
    rng = np.random.default_rng(9)
    tree, leaves = SumTree(100), np.zeros(100)
    for _ in range(20):
        indices = rng.integers(0, 100, 500)  # every index repeated ~5 times
        priorities = rng.uniform(0, 10, 500)
        tree.update(indices, priorities)
        apply_update(leaves, indices, priorities)
        assert_tree_consistent(tree, leaves)


def test_last_write_of_zero_can_empty_the_tree():
    tree = SumTree(3)
    tree.update([0, 0], [5.0, 0.0])
    assert tree.total == 0.0
    with pytest.raises(ValueError):
        tree.sample(1, np.random.default_rng(0))


def test_scalar_update_and_item_access():
    tree = SumTree(5)
    tree.update(3, 2.5)
    tree.update(np.int64(0), np.float64(1.5))
    assert item(tree[3]) == 2.5 and item(tree[0]) == 1.5 and item(tree[1]) == 0.0
    assert_tree_consistent(tree, np.array([1.5, 0.0, 0.0, 2.5, 0.0]))


# ----------------------------------------------------------------------------
# bad inputs
# ----------------------------------------------------------------------------


@pytest.mark.parametrize("capacity", [0, -1])
def test_capacity_below_one_rejected(capacity):
    with pytest.raises(ValueError):
        SumTree(capacity)


CAPACITY = 6
BAD_UPDATES = [
    ([0, 1], [1.0, -1.0], ValueError),
    ([0, 1], [1.0, -1e-300], ValueError),
    ([0, 1], [1.0, np.nan], ValueError),
    ([0, 1], [1.0, np.inf], ValueError),
    (2, np.nan, ValueError),
    ([0, -1], [1.0, 1.0], IndexError),
    ([0, CAPACITY], [1.0, 1.0], IndexError),
    (CAPACITY, 1.0, IndexError),
    ([0, 1], [1.0], ValueError),
    ([0], [1.0, 2.0], ValueError),
]


@pytest.mark.parametrize("indices, priorities, error", BAD_UPDATES)
def test_rejected_update_leaves_tree_unchanged(indices, priorities, error):
    leaves = np.array([3.0, 0.0, 1.0, 2.0, 0.0, 4.0])
    tree = filled_tree(leaves)
    heap_before = tree.tree.copy()
    with pytest.raises(error):
        tree.update(indices, priorities)
    np.testing.assert_array_equal(tree.tree, heap_before)
    assert_tree_consistent(tree, leaves)


@pytest.mark.parametrize("indices", [6, -1, [0, 6], [[1, 2], [3, 8]], np.array([0.0, 1.0])])
def test_item_access_rejects_indices_outside_the_capacity(indices):
    # capacity 6 pads the heap to 8 leaves: 6 and 7 exist in the array but are no slots
    tree = filled_tree(np.array([3.0, 0.0, 1.0, 2.0, 0.0, 4.0]))
    with pytest.raises(IndexError):
        tree[indices]


@pytest.mark.parametrize("value", [-1.0, -1e-300, np.nan, "past_total"])
def test_find_rejects_values_outside_zero_to_total(value):
    tree = filled_tree(np.array([1.0, 2.0, 3.0]))
    value = np.nextafter(tree.total, np.inf) if value == "past_total" else value
    with pytest.raises(ValueError):
        tree.find(np.array([1.0, value]))


def test_all_zero_tree_rejects_find_and_sample():
    rng = np.random.default_rng(0)
    fresh = SumTree(4)
    emptied = filled_tree(np.array([1.0, 2.0, 3.0, 4.0]))
    emptied.update(np.arange(4), np.zeros(4))
    for tree in (fresh, emptied):
        assert tree.total == 0.0
        with pytest.raises(ValueError):
            tree.find(np.array([0.0]))
        with pytest.raises(ValueError):
            tree.sample(4, rng)


ERROR_MESSAGES = [
    ([0, CAPACITY], [1.0, 1.0], IndexError, r"^indices must lie in \[0, 6\)$"),
    ([0, 9], [-1.0, 1.0], IndexError, r"^indices must lie in \[0, 6\)$"),  # indices come first
    ([0, 1], [1.0, -1.0], ValueError, "^priorities must be finite and non-negative$"),
    ([0, 1], [np.inf, 1.0], ValueError, "^priorities must be finite and non-negative$"),
    (np.array([0.0]), [1.0], TypeError, "^indices must be integers, got dtype float64$"),
    ([0, 1], [1.0], ValueError, r"^indices and priorities must be 1-D of the same length"),
]


@pytest.mark.parametrize("indices, priorities, error, message", ERROR_MESSAGES)
def test_rejected_update_says_why(indices, priorities, error, message):
    tree = filled_tree(np.array([3.0, 0.0, 1.0, 2.0, 0.0, 4.0]))
    with pytest.raises(error, match=message):
        tree.update(indices, priorities)


def test_priorities_beyond_float32_are_accepted():
    # unlike RankedPriorities, whose keys hold float32, the tree holds any finite float64
    tree = filled_tree(np.array([1.0, 0.0]))
    tree.update([1], [1e300])
    assert tree.total == 1e300 + 1.0 and item(tree[1]) == 1e300


def test_empty_update_changes_nothing():
    tree = filled_tree(np.array([3.0, 0.0, 1.0, 2.0, 0.0, 4.0]))
    heap_before = tree.tree.copy()
    tree.update([], [])
    tree.update(np.array([], dtype=np.int64), np.array([]))
    np.testing.assert_array_equal(tree.tree, heap_before)
