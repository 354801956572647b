"""Priority data structures for prioritized experience replay (Schaul et al. 2016).

Two structures, one per PER variant. Both are vectorized over a batch: one call samples a whole
minibatch and one call updates its priorities.

SumTree (proportional PER)
    A complete binary tree stored in one array. The leaves hold the priorities, every parent holds
    the sum of its two children, so the root holds the total. To draw leaf i with probability
    p_i / total, draw v uniformly in [0, total) and walk down from the root: go left if v is below
    the left child's sum, otherwise subtract that sum and go right. Update and search cost
    O(log capacity) each. Parents are always recomputed as left + right from fresh children (never
    by adding a delta), so rounding errors cannot accumulate in the root.
    Every numpy call costs about a microsecond however small its array, so a batch should take
    few of them: the top 10 levels (1023 nodes) are recomputed whole, one call per level, and
    searched with one prefix sum over their widest level; only deeper levels go node by node.

RankedPriorities (rank-based PER)
    Samples rank k (1 = largest priority) with probability k^-alpha / sum_j j^-alpha. That
    distribution depends only on how many transitions are stored, so it is tabulated once and a
    rank is drawn by a binary search in its cumulative sum. The hard part is the other half: which
    transition holds rank k *right now*, while every step changes the priorities of a minibatch.

    The paper keeps a binary heap and, like its authors' code, reads the heap array as if it were
    sorted, re-sorting every 100 updates; between re-sorts the ranks (and so the importance
    weights) are wrong. A balanced search tree is exact but costs a Python-level operation per
    element (sortedcontainers.SortedList: about 3.4 ms per step at N = 1e6, B = 256 here).

    This class is exact and vectorized. It keeps
      - a *snapshot*: every stored key, sorted, as it was at the last rebuild;
      - a *log*: the current keys of the entries that changed since then, sorted;
      - the positions of the snapshot entries those changes made *stale*, sorted.
    The true order is the snapshot without its stale entries, merged with the log. Rank queries
    answer that merge exactly with binary searches, without forming it (see `_select`). When the
    log grows past `rebuild_every` entries, it is merged into a new snapshot in O(N).
    Cost per step (sample B, then update B): O(B log N + L) for a log of L <= rebuild_every
    entries, plus the O(N) rebuild every ~rebuild_every / B steps; the ranks are exact at every
    call. Memory: about 30 bytes per slot. Measured here (benchmarks/bench_sumtree.py), a step
    of sample and update takes about 70 us at N = 1e4, B = 32 and 590 us at N = 1e6, B = 256,
    against 51 us and 144 us for SumTree: exact ranks cost 1.4x to 4x a sum tree.

    A key packs (priority, index) into one int64 whose ascending order is rank order: priority
    descending, ties broken by the smaller index. Priorities are rounded to float32 for that
    (the precision of the TD errors they come from).
"""

import numba
import numpy as np


def _as_update(indices, priorities, capacity):
    """Validate an update and return it as (int64 indices, float64 priorities), 1-D.

    Raises before anything is changed: TypeError for non-integer indices, ValueError for
    mismatched shapes or a negative, NaN or infinite priority, IndexError for an index outside
    [0, capacity).
    """
    indices = np.array(indices, ndmin=1, copy=None)  # no copy of an array that is already 1-D
    priorities = np.array(priorities, dtype=np.float64, ndmin=1, copy=None)
    if indices.size and indices.dtype.kind not in "iu":
        raise TypeError(f"indices must be integers, got dtype {indices.dtype}")
    if indices.ndim != 1 or priorities.shape != indices.shape:
        raise ValueError(
            f"indices and priorities must be 1-D of the same length, got shapes "
            f"{indices.shape} and {priorities.shape}"
        )
    # contiguous int64 and float64: the one signature the compiled loops are built for
    indices = np.ascontiguousarray(indices, dtype=np.int64)
    priorities = np.ascontiguousarray(priorities)
    if indices.size:
        _check_indices(indices, capacity)
        if not (priorities.min() >= 0 and priorities.max() < np.inf):  # False for NaN too
            raise ValueError("priorities must be finite and non-negative")
    return indices, priorities


def _check_indices(indices, capacity):
    """IndexError unless every index lies in [0, capacity)."""
    indices = np.asarray(indices)
    if indices.size and (indices.min() < 0 or indices.max() >= capacity):
        raise IndexError(f"indices must lie in [0, {capacity})")


def _last_writes(indices, priorities):
    """Of repeated indices keep the last (index, priority) pair, as sequential writes would."""
    ordered = np.sort(indices)
    if not (ordered[1:] == ordered[:-1]).any():
        return indices, priorities
    # np.unique keeps first occurrences, so search the reversed arrays to keep the last ones.
    _, last = np.unique(indices[::-1], return_index=True)
    keep = indices.size - 1 - last
    return indices[keep], priorities[keep]


# The two loops below are the whole sum tree. They are plain Python, compiled by numba: a tree
# walk is a chain of dependent scalar steps, which numpy cannot vectorize across levels.


@numba.njit(cache=True)
def _set_leaves(tree, size, indices, priorities):
    """Write each priority into its leaf, then recompute the leaf's ancestors bottom up.

    In order, so of repeated indices the last write wins. Each parent is recomputed as the sum of
    its current children, never adjusted by a delta, so rounding errors cannot accumulate.
    """
    for i in range(indices.size):
        node = size + indices[i]
        tree[node] = priorities[i]
        while node > 1:
            node >>= 1
            tree[node] = tree[2 * node] + tree[2 * node + 1]


@numba.njit(cache=True)
def _find_leaves(tree, size, values):
    """For each value, walk from the root to the leaf whose prefix-sum range holds it."""
    leaves = np.empty(values.size, dtype=np.int64)
    for i in range(values.size):
        value, node = values[i], 1
        while node < size:
            left = tree[2 * node]
            # A value at (or rounded past) the end of the left sum goes right, unless the right
            # subtree is empty: then it stays left, whose sum is positive. So no zero leaf is
            # ever returned, not even for value == total.
            if value >= left and tree[2 * node + 1] > 0:
                value -= left
                node = 2 * node + 1
            else:
                node = 2 * node
        leaves[i] = node - size
    return leaves


class SumTree:
    """Leaves hold priorities, each parent the sum of its two children."""

    def __init__(self, capacity: int):
        if int(capacity) != capacity or capacity < 1:
            raise ValueError(f"capacity must be an integer >= 1, got {capacity}")
        self.capacity = int(capacity)
        # Heap layout: root at 1, children of node k at 2k and 2k + 1, leaves at [size, 2 size).
        # size is a power of two so that all leaves sit at the same depth; padding leaves stay 0.
        self.size = 1 << (self.capacity - 1).bit_length()
        self.tree = np.zeros(2 * self.size)

    @property
    def total(self) -> float:
        return float(self.tree[1])

    def __getitem__(self, indices) -> np.ndarray:
        indices = np.asarray(indices)
        _check_indices(indices, self.capacity)
        return self.tree[self.size + indices]

    def update(self, indices, priorities) -> None:
        indices, priorities = _as_update(indices, priorities, self.capacity)
        _set_leaves(self.tree, self.size, indices, priorities)

    def find(self, values) -> np.ndarray:
        """For each v, the leaf i with prefix(i) <= v < prefix(i) + p_i (never a zero leaf)."""
        values = np.array(values, dtype=np.float64, ndmin=1, copy=None)
        total = self.tree[1]
        if total <= 0:
            raise ValueError("cannot search a tree whose priorities are all zero")
        if not np.all((values >= 0) & (values <= total)):  # also catches NaN
            raise ValueError(f"values must lie in [0, total={total}]")
        return _find_leaves(self.tree, self.size, values.ravel()).reshape(values.shape)

    def sample(self, batch_size: int, rng: np.random.Generator) -> np.ndarray:
        """Stratified: draw j lies in the j-th of batch_size equal slices of [0, total)."""
        total = self.tree[1]
        if total <= 0:
            raise ValueError("cannot sample from a tree whose priorities are all zero")
        values = (np.arange(batch_size) + rng.random(batch_size)) * (total / batch_size)
        # A value that rounding pushes to total or past it is handled by the walk.
        return _find_leaves(self.tree, self.size, values)


def _keys(priorities, indices):
    """int64 keys whose ascending order is descending priority, then ascending index.

    priorities: float32, non-negative. For those the bit pattern grows with the value, so
    (0x7FFFFFFF - bits) shrinks with it; the index fills the low 32 bits.
    """
    bits = (priorities + np.float32(0)).view(np.uint32)  # + 0 turns -0.0 into +0.0
    return (0x7FFFFFFF - bits.astype(np.int64)) << 32 | indices


def _index(keys):
    return keys & 0xFFFFFFFF


def _insert(keys, values, new_keys, new_values):
    """Merge sorted new_keys (with their values) into sorted keys (with theirs)."""
    slots = np.searchsorted(keys, new_keys) + np.arange(new_keys.size)
    old = np.ones(keys.size + new_keys.size, dtype=bool)
    old[slots] = False
    merged_keys, merged_values = np.empty(old.size, keys.dtype), np.empty(old.size, values.dtype)
    merged_keys[slots], merged_keys[old] = new_keys, keys
    merged_values[slots], merged_values[old] = new_values, values
    return merged_keys, merged_values


class RankedPriorities:
    """Stored indices in order of priority; rank k is drawn with probability k^-alpha / Z."""

    def __init__(self, capacity: int, alpha: float, rebuild_every: int | None = None):
        if int(capacity) != capacity or not 1 <= capacity < 2**31:
            raise ValueError(f"capacity must be an integer in [1, 2^31), got {capacity}")
        if not (np.isfinite(alpha) and alpha >= 0):
            raise ValueError(f"alpha must be finite and >= 0, got {alpha}")
        self.capacity = int(capacity)
        self.alpha = float(alpha)
        # Rebuilding costs O(N) and a long log O(log length) per step: balance near sqrt(N).
        self.rebuild_every = rebuild_every or max(128, 4 * int(np.sqrt(self.capacity)))
        # Z for n stored entries is cumulative[n - 1].
        self.cumulative = np.cumsum(self._rank_weights(np.arange(self.capacity)))
        self.priorities = np.zeros(self.capacity, dtype=np.float32)
        self.keys = np.zeros(self.capacity, dtype=np.int64)  # current key of each index
        self.stored = np.zeros(self.capacity, dtype=bool)
        self.count = 0
        self.in_log = np.zeros(self.capacity, dtype=bool)  # is the current key in the log?
        self.snapshot = np.zeros(0, dtype=np.int64)
        self.stale = np.zeros(0, dtype=np.int64)  # positions in snapshot no longer current
        self.log = np.zeros(0, dtype=np.int64)
        self.log_pos = np.zeros(0, dtype=np.int64)  # where each log key would sit in snapshot

    def __len__(self) -> int:
        return self.count

    def __getitem__(self, indices) -> np.ndarray:
        indices = np.asarray(indices)
        _check_indices(indices, self.capacity)
        return self.priorities[indices]

    def _rank_weights(self, positions) -> np.ndarray:
        """rank^-alpha for 0-based positions (rank = position + 1)."""
        return (positions + 1.0) ** -self.alpha

    def update(self, indices, priorities) -> None:
        indices, priorities = _last_writes(*_as_update(indices, priorities, self.capacity))
        priorities = priorities.astype(np.float32)
        if indices.size and not priorities.max() < np.inf:
            raise ValueError("priorities must fit in float32")
        new_keys = _keys(priorities, indices)
        old_keys, in_log = self.keys[indices], self.in_log[indices]
        # An entry that changed before since the rebuild leaves the log ...
        if in_log.any():
            stays = np.ones(self.log.size, dtype=bool)
            stays[np.searchsorted(self.log, old_keys[in_log])] = False
            self.log, self.log_pos = self.log[stays], self.log_pos[stays]
        # ... one that did not makes its snapshot entry stale.
        in_snapshot = self.stored[indices] & ~in_log
        if in_snapshot.any():
            stale = np.searchsorted(self.snapshot, old_keys[in_snapshot])
            self.stale = np.sort(np.concatenate([self.stale, stale]))
        # Either way its new key joins the log.
        self.count += indices.size - int(np.count_nonzero(self.stored[indices]))
        self.stored[indices] = self.in_log[indices] = True
        self.priorities[indices], self.keys[indices] = priorities, new_keys
        new_keys.sort()
        self.log, self.log_pos = _insert(
            self.log, self.log_pos, new_keys, np.searchsorted(self.snapshot, new_keys)
        )
        if self.log.size > self.rebuild_every:
            self._rebuild()

    def _log_positions(self) -> np.ndarray:
        """Where each log entry sits in the true order (0-based): the log entries before it plus
        the snapshot entries before it that are still current."""
        current_before = self.log_pos - np.searchsorted(self.stale, self.log_pos)
        return np.arange(self.log.size) + current_before

    def _rebuild(self) -> None:
        """Merge the log into the snapshot: O(N), since both are sorted."""
        from_log = np.zeros(self.count, dtype=bool)
        from_log[self._log_positions()] = True
        current = np.ones(self.snapshot.size, dtype=bool)
        current[self.stale] = False
        snapshot = np.empty(self.count, dtype=np.int64)
        snapshot[from_log] = self.log
        snapshot[~from_log] = self.snapshot[current]
        self.snapshot = snapshot
        self.stale = np.zeros(0, dtype=np.int64)
        self.log = np.zeros(0, dtype=np.int64)
        self.log_pos = np.zeros(0, dtype=np.int64)
        self.in_log[:] = False

    def _select(self, positions) -> np.ndarray:
        """Indices at the given 0-based positions of the true order (rank - 1)."""
        keys = np.empty(positions.shape, dtype=np.int64)
        log_at = self._log_positions()
        before = np.searchsorted(log_at, positions)  # log entries ahead of each position
        from_log = before < self.log.size
        from_log[from_log] = log_at[before[from_log]] == positions[from_log]
        keys[from_log] = self.log[before[from_log]]
        # The others are the q-th current snapshot entry. With stale positions s_i sorted,
        # s_i - i counts the current entries before s_i, so entry q sits at q + #{i: s_i - i <= q}.
        rest = ~from_log
        q = positions[rest] - before[rest]
        current_before = self.stale - np.arange(self.stale.size)
        keys[rest] = self.snapshot[q + np.searchsorted(current_before, q, side="right")]
        return _index(keys)

    def sample(self, batch_size: int, rng: np.random.Generator):
        """(indices, probabilities): draw j is a rank from the j-th of batch_size equal slices."""
        if self.count == 0:
            raise ValueError("cannot sample before any priority is stored")
        cumulative = self.cumulative[: self.count]
        total = cumulative[-1]
        values = (np.arange(batch_size) + rng.random(batch_size)) * (total / batch_size)
        # side="right": v in [cumulative[r-1], cumulative[r]) draws position r; a v rounded up
        # to total would fall off the end.
        positions = np.minimum(np.searchsorted(cumulative, values, side="right"), self.count - 1)
        return self._select(positions), self._rank_weights(positions) / total

    def ranks(self) -> np.ndarray:
        """1-based rank of every stored index (0 where none is stored), by a full sort."""
        indices = np.flatnonzero(self.stored)
        order = indices[np.argsort(_keys(self.priorities[indices], indices))]
        ranks = np.zeros(self.capacity, dtype=np.int64)
        ranks[order] = np.arange(1, order.size + 1)
        return ranks

    def probabilities(self) -> np.ndarray:
        """Probability that one draw of `sample` picks each index (0 where none is stored)."""
        ranks = self.ranks()
        probabilities = np.zeros(self.capacity)
        stored = ranks > 0
        total = self.cumulative[self.count - 1]
        probabilities[stored] = self._rank_weights(ranks[stored] - 1) / total
        return probabilities
