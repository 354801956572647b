"""Priority data structures for prioritized experience replay (Schaul et al. 2016).

Two structures, one per PER variant. Each call handles a whole minibatch: one call samples it,
one call updates its priorities.

SumTree (proportional PER)
    A complete binary tree stored in one array. The leaves hold the priorities, every parent holds
    the sum of its two children, so the root holds the total. To draw leaf i with probability
    p_i / total, draw v uniformly in [0, total) and walk down from the root: go left if v is below
    the left child's sum, otherwise subtract that sum and go right. Update and search cost
    O(log capacity) each. Parents are always recomputed as left + right from fresh children (never
    by adding a delta), so rounding errors cannot accumulate in the root.

RankedPriorities (rank-based PER)
    Samples rank k (1 = largest priority) with probability k^-alpha / sum_j j^-alpha. That
    distribution depends only on how many transitions are stored, so it is tabulated once and a
    rank is drawn by a binary search in its cumulative sum. The hard part is the other half: which
    transition holds rank k *right now*, while every step changes the priorities of a minibatch.

    The paper keeps a binary heap and, like its authors' code, reads the heap array as if it were
    sorted, re-sorting every 100 updates; between re-sorts the ranks (and so the importance
    weights) are wrong. A balanced search tree with subtree sizes would be exact, but it is long,
    fiddly code (rotations or splits).

    This class is exact and needs only sorted arrays, merges and binary searches. It keeps
      - a *snapshot*: every stored key, sorted, as it was at the last rebuild;
      - a *log*: the current keys of the entries that changed since then, sorted;
      - the positions of the snapshot entries those changes made *stale*, sorted.
    The true order is the snapshot without its stale entries, merged with the log. Rank queries
    answer that merge exactly with binary searches, without forming it (see `_select`). When the
    log grows past `rebuild_every` entries, it is merged into a new snapshot in O(N).
    Cost per step (sample B, then update B): O(B log N + L) for a log of L <= rebuild_every
    entries, plus the O(N) rebuild every ~rebuild_every / B steps; the ranks are exact at every
    call, whenever the rebuilds come. Memory: 25 bytes per slot, plus the three small arrays.

    A key packs (priority, index) into one int64 whose ascending order is rank order: priority
    descending, ties broken by the smaller index. Priorities are rounded to float32 for that
    (the precision of the TD errors they come from), and read back from the keys.

Both check an update's values before they change anything: a rejected update changes nothing.

Speed
    The loops are compiled with numba (`@numba.njit`): they read as plain Python and run as machine
    code. A tree walk is a chain of dependent scalar steps; numpy can only vectorize it across the
    batch, one call per tree level, at about a microsecond per call however small its array. The
    methods pass contiguous int64 / float64 arrays on, so each loop is compiled once, on first use
    (about 10 s for all of them), and cached in __pycache__. Inside the training loop every call
    into numpy, numba or torch costs several microseconds, because the network update evicts the
    caches in between; so an update is one compiled call, its checks included, and the log and
    stale positions are changed in place, in arrays with room to spare, rather than returned anew.
    benchmarks/bench_sumtree.py times a step of sample and update; at 1e6 entries most of
    RankedPriorities' time is cache misses, in binary searches of an 8 MB snapshot and an 8 MB
    table of cumulative weights. (A balanced tree in pure Python, sortedcontainers.SortedList,
    took about 3.4 ms per step at N = 1e6, B = 256, several times as long.)
"""

import numba
import numpy as np

FLOAT32_MAX = float(np.finfo(np.float32).max)  # RankedPriorities' keys hold float32 priorities
TOO_LARGE_FOR_FLOAT32 = f"priorities must be at most {FLOAT32_MAX:g}"


def _as_update(indices, priorities):
    """An update as (int64 indices, float64 priorities), 1-D and contiguous: the one signature
    the compiled loops are built for. Arrays that are that already are not copied.

    TypeError for non-integer indices, ValueError for mismatched shapes. The values are checked
    by the compiled update itself (`_check_update`), before it changes anything.
    """
    indices = np.ascontiguousarray(indices)
    priorities = np.ascontiguousarray(priorities, dtype=np.float64)
    if indices.size and indices.dtype.kind not in "iu":
        raise TypeError(f"indices must be integers, got dtype {indices.dtype}")
    if indices.ndim != 1 or priorities.shape != indices.shape:
        raise ValueError(
            f"indices and priorities must be 1-D of the same length, got shapes "
            f"{indices.shape} and {priorities.shape}"
        )
    if indices.dtype != np.int64:
        indices = indices.astype(np.int64)
    return indices, priorities


@numba.njit(cache=True)
def _check_update(indices, priorities, capacity, float32):
    """Raise for the first check an update fails: IndexError for an index outside [0, capacity),
    else ValueError for a negative, NaN or infinite priority or, if float32, one too large for a
    float32, whichever comes first."""
    if not _all_within(indices, capacity):
        raise IndexError(f"indices must lie in [0, {capacity})")
    for priority in priorities:
        if not 0 <= priority < np.inf:  # False for NaN too
            raise ValueError("priorities must be finite and non-negative")
        if float32 and priority > FLOAT32_MAX:
            raise ValueError(TOO_LARGE_FOR_FLOAT32)  # numba cannot format a float at run time


def _check_indices(indices, capacity):
    """IndexError unless indices (an array of any shape) are integers in [0, capacity)."""
    if indices.dtype.kind not in "iu" or not _all_within(indices.ravel(), capacity):
        raise IndexError(f"indices must be integers in [0, {capacity})")


@numba.njit(cache=True)
def _all_within(indices, capacity):
    """Does every index lie in [0, capacity)? One pass, where numpy's min and max take two."""
    for index in indices:
        if not 0 <= index < capacity:
            return False
    return True


# The sum tree's loops (and the stratified draws that RankedPriorities shares).


@numba.njit(cache=True)
def _stratified(total, uniforms):
    """Draw j at (j + u_j) / B of total: one draw in each of B equal slices of [0, total)."""
    batch_size = uniforms.size
    values = np.empty(batch_size)
    for j, u in enumerate(uniforms):
        values[j] = (j + u) * (total / batch_size)
    return values


@numba.njit(cache=True)
def _set_leaves(tree, size, capacity, indices, priorities):
    """Write each priority into its leaf, then recompute the leaf's ancestors bottom up.

    In order, so of repeated indices the last write wins. Each parent is recomputed as the sum of
    its current children, never adjusted by a delta, so rounding errors cannot accumulate.
    Checks every value first (`_check_update`), so a rejected update changes nothing.
    """
    _check_update(indices, priorities, capacity, False)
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


@numba.njit(cache=True)
def _sample_leaves(tree, size, uniforms):
    """Stratified draws of leaves: the whole batch in one compiled call."""
    return _find_leaves(tree, size, _stratified(tree[1], uniforms))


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
        indices, priorities = _as_update(indices, priorities)
        _set_leaves(self.tree, self.size, self.capacity, indices, priorities)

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
        # A value that rounding pushes to total or past it is handled by the walk.
        return _sample_leaves(self.tree, self.size, rng.random(batch_size))


NOT_STORED = -1  # the key of an index that holds no priority; real keys are positive
INDEX_BITS = 0xFFFFFFFF  # a key's low 32 bits hold its index


def _priorities(keys):
    """The float32 priorities that keys were made from (0 for NOT_STORED)."""
    magnitudes = (0x7FFFFFFF - (keys >> 32)).astype(np.uint32)
    return np.where(keys == NOT_STORED, np.float32(0), magnitudes.view(np.float32))


@numba.njit(cache=True)
def _keys(priorities, indices):
    """int64 keys whose ascending order is descending priority, then ascending index.

    priorities: float32, non-negative. For those the bit pattern grows with the value, so
    (0x7FFFFFFF - bits) shrinks with it; the index fills the low 32 bits.
    """
    bits = priorities.view(np.uint32)
    keys = np.empty(indices.size, dtype=np.int64)
    for i in range(indices.size):
        magnitude = np.int64(bits[i] & 0x7FFFFFFF)  # clears the sign of -0.0, the one negative
        keys[i] = (0x7FFFFFFF - magnitude) << 32 | indices[i]
    return keys


@numba.njit(cache=True)
def _last_writes(indices):
    """Positions in indices of the last write to each distinct index."""
    order = np.argsort(indices, kind="mergesort")  # stable: repeats stay in write order
    last = np.ones(order.size, dtype=np.bool_)
    for k in range(order.size - 1):
        last[k] = indices[order[k]] != indices[order[k + 1]]
    return order[last]


@numba.njit(cache=True)
def _merge_into(a, a_values, n, b, b_values):
    """Merge sorted b into the sorted a[:n], in place, and move each entry's value along with it.

    a and a_values must have room for n + b.size entries. The merge runs from the back, so every
    entry of a is read before its slot is overwritten.
    """
    i, j = n - 1, b.size - 1
    for k in range(n + b.size - 1, -1, -1):
        if j < 0:
            break  # a[:i + 1] is already in place
        if i >= 0 and a[i] > b[j]:
            a[k], a_values[k], i = a[i], a_values[i], i - 1
        else:
            a[k], a_values[k], j = b[j], b_values[j], j - 1


@numba.njit(cache=True)
def _change_keys(keys, in_log, snapshot, stale, n_stale, log, log_pos, n_log, indices, priorities):
    """Give each of `indices` the key of its new priority (of repeats, the last one).

    Changes stale[:n_stale], log[:n_log] and log_pos[:n_log] in place, which must have room for
    indices.size more entries. Returns the new lengths and how many of the indices were not
    stored before. Checks every value first (`_check_update`), so a rejected update changes
    nothing.
    """
    _check_update(indices, priorities, keys.size, True)
    writes = _last_writes(indices)
    indices = indices[writes]
    priorities = priorities[writes].astype(np.float32)  # the precision the keys hold
    new_keys = _keys(priorities, indices)
    leaving = np.zeros(n_log, dtype=np.bool_)  # log entries whose key is replaced
    made_stale = np.empty(indices.size, dtype=np.int64)
    n_made = n_new = 0
    for i, index in enumerate(indices):
        if in_log[index]:
            # changed before since the rebuild: its old key leaves the log
            leaving[np.searchsorted(log[:n_log], keys[index])] = True
        elif keys[index] != NOT_STORED:
            # the first change since the rebuild: its snapshot entry goes stale
            made_stale[n_made] = np.searchsorted(snapshot, keys[index])
            n_made += 1
        else:
            n_new += 1
        keys[index], in_log[index] = new_keys[i], True
    made_stale = np.sort(made_stale[:n_made])
    # Stale positions carry no values: each array stands in as its own.
    _merge_into(stale, stale, n_stale, made_stale, made_stale)
    kept = 0  # close the gaps the leaving keys leave
    for j in range(n_log):
        if not leaving[j]:
            log[kept], log_pos[kept], kept = log[j], log_pos[j], kept + 1
    # Either way the new key joins the log, with the number of snapshot entries below it.
    arriving = np.sort(new_keys)
    _merge_into(log, log_pos, kept, arriving, np.searchsorted(snapshot, arriving))
    return n_stale + n_made, kept + arriving.size, n_new


@numba.njit(cache=True)
def _rebuild(snapshot, stale, log):
    """The true order as one sorted array: the snapshot's current entries merged with the log."""
    merged = np.empty(snapshot.size - stale.size + log.size, dtype=np.int64)
    i = j = s = 0  # the next snapshot entry, log entry and stale position
    for k in range(merged.size):
        while s < stale.size and stale[s] == i:  # skip the stale entries
            i, s = i + 1, s + 1
        if j == log.size or (i < snapshot.size and snapshot[i] < log[j]):
            merged[k], i = snapshot[i], i + 1
        else:
            merged[k], j = log[j], j + 1
    return merged


@numba.njit(cache=True)
def _select(snapshot, stale, log, log_pos, positions):
    """Indices at the given 0-based positions (rank - 1) of the true order: the snapshot without
    its stale entries, merged with the log."""
    # Where each log entry sits in the true order: the log entries before it, plus the snapshot
    # entries before it (log_pos) that are still current. Both are sorted: one forward sweep.
    log_at = np.empty(log.size, dtype=np.int64)
    stale_before = 0
    for j in range(log.size):
        while stale_before < stale.size and stale[stale_before] < log_pos[j]:
            stale_before += 1
        log_at[j] = j + log_pos[j] - stale_before
    # With the stale positions s_i sorted, s_i - i counts the current entries before s_i, so the
    # q-th current snapshot entry (0-based) sits at q + #{i : s_i - i <= q}.
    current_before = stale - np.arange(stale.size)
    indices = np.empty(positions.size, dtype=np.int64)
    for k, position in enumerate(positions):
        before = np.searchsorted(log_at, position)  # log entries ahead of this position
        if before < log.size and log_at[before] == position:
            key = log[before]
        else:
            q = position - before
            key = snapshot[q + np.searchsorted(current_before, q, side="right")]
        indices[k] = key & INDEX_BITS
    return indices


@numba.njit(cache=True)
def _rank_weights(positions, alpha):
    """rank^-alpha for 0-based positions (rank = position + 1)."""
    return (positions + 1.0) ** -alpha


@numba.njit(cache=True)
def _sample_ranked(
    cumulative, count, alpha, snapshot, stale, n_stale, log, log_pos, n_log, uniforms
):
    """Stratified over the rank distribution of count entries: (indices, probabilities) of the
    draws. The log and stale positions are log[:n_log], log_pos[:n_log] and stale[:n_stale]."""
    cumulative, stale = cumulative[:count], stale[:n_stale]
    log, log_pos = log[:n_log], log_pos[:n_log]
    total = cumulative[-1]
    # cumulative[r] sums the weights of positions 0..r, so position r covers
    # [cumulative[r - 1], cumulative[r]): side="right" finds it. A value rounded up to the total
    # would fall past the end.
    positions = np.searchsorted(cumulative, _stratified(total, uniforms), side="right")
    positions = np.minimum(positions, cumulative.size - 1)
    indices = _select(snapshot, stale, log, log_pos, positions)
    return indices, _rank_weights(positions, alpha) / total


class RankedPriorities:
    """Stored indices in order of priority; rank k is drawn with probability k^-alpha / Z."""

    def __init__(self, capacity: int, alpha: float, rebuild_every: int | None = None):
        if int(capacity) != capacity or not 1 <= capacity < 2**31:
            raise ValueError(f"capacity must be an integer in [1, 2^31), got {capacity}")
        if not (np.isfinite(alpha) and alpha >= 0):
            raise ValueError(f"alpha must be finite and >= 0, got {alpha}")
        self.capacity = int(capacity)
        self.alpha = float(alpha)
        # A rebuild costs O(N), a step O(B log N + log length): balance the two near sqrt(N).
        self.rebuild_every = rebuild_every or max(128, 4 * int(np.sqrt(self.capacity)))
        # Z for n stored entries is cumulative[n - 1].
        self.cumulative = np.cumsum(_rank_weights(np.arange(self.capacity), self.alpha))
        self.keys = np.full(self.capacity, NOT_STORED)  # the current key of each index
        self.count = 0
        self.in_log = np.zeros(self.capacity, dtype=bool)  # is the current key in the log?
        self.snapshot = np.zeros(0, dtype=np.int64)
        # The log and the stale positions sit at the front of arrays with room to spare, so that
        # an update changes them in place: log[:n_log], log_pos[:n_log] and stale[:n_stale].
        # The log holds at most one key per index, and stale no more entries than the log.
        room = min(self.rebuild_every + 64, self.capacity)
        self.stale = np.empty(room, dtype=np.int64)  # positions in snapshot no longer current
        self.log = np.empty(room, dtype=np.int64)
        self.log_pos = np.empty(room, dtype=np.int64)  # snapshot entries below each log key
        self.n_stale = self.n_log = 0

    def __len__(self) -> int:
        return self.count

    def __getitem__(self, indices) -> np.ndarray:
        indices = np.asarray(indices)
        _check_indices(indices, self.capacity)
        return _priorities(self.keys[indices])

    def update(self, indices, priorities) -> None:
        indices, priorities = _as_update(indices, priorities)
        needed = min(self.n_log + indices.size, self.capacity)  # if every index joins the log
        if needed > self.log.size:  # grow; np.resize keeps the entries in use
            room = min(2 * needed, self.capacity)
            self.stale, self.log, self.log_pos = (
                np.resize(a, room) for a in (self.stale, self.log, self.log_pos)
            )
        self.n_stale, self.n_log, n_new = _change_keys(
            self.keys, self.in_log, self.snapshot, self.stale, self.n_stale, self.log,
            self.log_pos, self.n_log, indices, priorities,
        )  # fmt: skip
        self.count += n_new
        if self.n_log > self.rebuild_every:
            self._rebuild()

    def _rebuild(self) -> None:
        """Merge the log into the snapshot: O(N), since both are sorted."""
        log = self.log[: self.n_log]
        self.snapshot = _rebuild(self.snapshot, self.stale[: self.n_stale], log)
        self.in_log[log & INDEX_BITS] = False
        self.n_log = self.n_stale = 0

    def sample(self, batch_size: int, rng: np.random.Generator):
        """(indices, probabilities): draw j is a rank from the j-th of batch_size equal slices."""
        if self.count == 0:
            raise ValueError("cannot sample before any priority is stored")
        return _sample_ranked(
            self.cumulative, self.count, self.alpha, self.snapshot, self.stale, self.n_stale,
            self.log, self.log_pos, self.n_log, rng.random(batch_size),
        )  # fmt: skip

    def ranks(self) -> np.ndarray:
        """1-based rank of every stored index (0 where none is stored), by a full sort."""
        indices = np.flatnonzero(self.keys != NOT_STORED)
        order = indices[np.argsort(self.keys[indices])]
        ranks = np.zeros(self.capacity, dtype=np.int64)
        ranks[order] = np.arange(1, order.size + 1)
        return ranks

    def probabilities(self) -> np.ndarray:
        """Probability that one draw of `sample` picks each index (0 where none is stored)."""
        ranks = self.ranks()
        probabilities = np.zeros(self.capacity)
        stored = ranks > 0
        total = self.cumulative[self.count - 1]
        probabilities[stored] = _rank_weights(ranks[stored] - 1, self.alpha) / total
        return probabilities
