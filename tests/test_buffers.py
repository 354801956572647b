"""Tests of the three scripts' ReplayBuffer classes against the documented interface.

uniform:      sample(B) -> (batch, indices)
PER variants: sample(B, beta) -> (batch, weights, indices), update_priorities

The PER tests compare the buffers with ``PriorityModel``, a direct transcription of
the specification (priorities, running maximum, rank / proportional probabilities).
"""

import importlib
import math

import numpy as np
import pytest
import torch
from scipy import stats

P_THRESHOLD = 1e-3  # significance level of every statistical test below

UNIFORM = "ddpg_uniform"
PROPORTIONAL = "ddpg_per_proportional"
RANK = "ddpg_per_rank"
ALL_SCRIPTS = [UNIFORM, PROPORTIONAL, RANK]
PER_SCRIPTS = [PROPORTIONAL, RANK]
DEFAULT_ALPHA = {PROPORTIONAL: 0.6, RANK: 0.7}
DEFAULT_EPS = 1e-6  # proportional only

OBS_DIM = 3
ACTION_DIM = 2
FIELDS = ("observations", "actions", "rewards", "next_observations", "terminations")


# --------------------------------------------------------------------------- helpers


def load(script):
    return importlib.import_module(script)


def make_buffer(script, size, seed=0, **options):
    return load(script).ReplayBuffer(size, OBS_DIM, ACTION_DIM, device="cpu", seed=seed, **options)


def transition(i):
    """Transition number i; every field encodes i (values exactly representable in float32)."""
    k = np.arange(OBS_DIM)
    obs = (i + k / 8).astype(np.float32)
    action = (-(i / 4) - np.arange(ACTION_DIM) / 8).astype(np.float32)
    reward = 0.5 * i
    next_obs = obs + 1000
    terminated = i % 3 == 0
    return obs, action, reward, next_obs, terminated


def transition_row(i):
    """transition(i) as a dict of flat float32 arrays keyed like the buffer fields."""
    obs, action, reward, next_obs, terminated = transition(i)
    values = (obs, action, [reward], next_obs, [float(terminated)])
    return {f: np.asarray(v, dtype=np.float32).reshape(-1) for f, v in zip(FIELDS, values)}


def fill(rb, n, start=0):
    for i in range(start, start + n):
        rb.add(*transition(i))


def stored_row(rb, slot):
    return {f: np.asarray(getattr(rb, f)[slot], dtype=np.float32).reshape(-1) for f in FIELDS}


def decode(obs_row):
    """The transition number that produced an observation row."""
    return int(round(float(obs_row[0])))


def draw(rb, script, batch_size, beta=0.4):
    """One call of sample(); returns (batch, weights, indices), the last two None for uniform."""
    if script == UNIFORM:
        batch, indices = rb.sample(batch_size)
        return batch, None, indices
    batch, weights, indices = rb.sample(batch_size, beta)
    return batch, weights, indices


def batch_rows(batch):
    """List of per-row dicts (numpy, flattened) of a sampled batch."""
    arrays = {f: getattr(batch, f).detach().cpu().numpy() for f in FIELDS}
    n = arrays["observations"].shape[0]
    return [{f: arrays[f][b].reshape(-1) for f in FIELDS} for b in range(n)]


def assert_rows_equal(actual, expected, context=""):
    for f in FIELDS:
        np.testing.assert_array_equal(actual[f], expected[f], err_msg=f"{context} field {f}")


def sampled_indices(rb, script, n_batches, batch_size, beta=0.4):
    """All indices of n_batches PER draws, shape (n_batches, batch_size)."""
    return np.stack([np.asarray(draw(rb, script, batch_size, beta)[2]) for _ in range(n_batches)])


def chi_square_p(counts, probabilities):
    probabilities = np.asarray(probabilities, dtype=np.float64)
    expected = probabilities / probabilities.sum() * counts.sum()
    assert expected.min() >= 5, "test design: too few draws for a chi-square test"
    return stats.chisquare(counts, expected).pvalue


def reference_probabilities(script, priorities, alpha):
    """P(i) exactly as the specification defines it for the given priorities."""
    priorities = np.asarray(priorities, dtype=np.float64)
    if script == PROPORTIONAL:
        scaled = priorities**alpha
    else:  # rank 1 = largest priority; ties: smaller slot first
        n = len(priorities)
        order = np.lexsort((np.arange(n), -priorities))
        ranks = np.empty(n, dtype=np.float64)
        ranks[order] = np.arange(1, n + 1)
        scaled = ranks ** (-alpha)
    return scaled / scaled.sum()


class PriorityModel:
    """The specification's priority bookkeeping for one PER buffer."""

    def __init__(self, script, capacity, alpha, eps=DEFAULT_EPS):
        self.script = script
        self.capacity = capacity
        self.alpha = alpha
        self.eps = eps if script == PROPORTIONAL else 0.0
        self.priorities = np.zeros(capacity)
        self.max_priority = 1.0
        self.pos = 0
        self.size = 0

    def add(self, n=1):
        for _ in range(n):
            self.priorities[self.pos] = self.max_priority
            self.pos = (self.pos + 1) % self.capacity
            self.size = min(self.size + 1, self.capacity)

    def update(self, indices, td_errors):
        p = np.abs(np.asarray(td_errors, dtype=np.float64)) + self.eps
        self.priorities[np.asarray(indices)] = p
        self.max_priority = max(self.max_priority, float(p.max()))

    def probabilities(self):
        return reference_probabilities(self.script, self.priorities[: self.size], self.alpha)


def make_per(script, capacity, n_added, seed=0, **options):
    """A PER buffer with n_added transitions and its PriorityModel twin."""
    rb = make_buffer(script, capacity, seed=seed, **options)
    model = PriorityModel(
        script,
        capacity,
        options.get("alpha", DEFAULT_ALPHA[script]),
        options.get("eps", DEFAULT_EPS),
    )
    fill(rb, n_added)
    model.add(n_added)
    return rb, model


def update_both(rb, model, indices, td_errors, as_torch=False):
    indices = np.asarray(indices, dtype=np.int64)
    td_errors = np.asarray(td_errors, dtype=np.float64)
    rb.update_priorities(
        indices, torch.tensor(td_errors, dtype=torch.float32) if as_torch else td_errors
    )
    # the buffer may store float32: model the value it was actually given
    model.update(indices, td_errors.astype(np.float32) if as_torch else td_errors)


def buffer_probabilities(rb):
    """The probability with which one draw of rb.sample picks each stored transition, read off
    the buffer's priority structure."""
    if hasattr(rb.priorities, "total"):  # proportional: a sum tree of p^alpha
        return rb.priorities[np.arange(len(rb))] / rb.priorities.total
    return rb.priorities.probabilities()[: len(rb)]  # rank-based: RankedPriorities


def assert_probabilities(rb, model, rtol=1e-5):
    p = np.asarray(buffer_probabilities(rb), dtype=np.float64)
    expected = model.probabilities()
    assert p.shape == expected.shape == (len(rb),)
    assert np.isclose(p.sum(), 1.0, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(p, expected, rtol=rtol, atol=0)


# --------------------------------------------------------------------------- all buffers


@pytest.fixture(params=ALL_SCRIPTS)
def script(request):
    return request.param


@pytest.fixture(params=PER_SCRIPTS)
def per_script(request):
    return request.param


def test_storage_layout_of_an_empty_buffer(script):
    size = 7
    rb = make_buffer(script, size)
    assert len(rb) == 0
    assert rb.pos == 0
    assert isinstance(rb.rng, np.random.Generator)
    assert rb.observations.shape == (size, OBS_DIM)
    assert rb.next_observations.shape == (size, OBS_DIM)
    assert rb.actions.shape == (size, ACTION_DIM)
    assert rb.rewards.reshape(-1).shape == (size,)
    assert rb.terminations.reshape(-1).shape == (size,)


def test_add_stores_each_transition_at_pos(script):
    size, n = 10, 6
    rb = make_buffer(script, size)
    for i in range(n):
        assert rb.pos == i
        rb.add(*transition(i))
        assert len(rb) == i + 1
        assert_rows_equal(stored_row(rb, i), transition_row(i), f"slot {i}")
    assert rb.pos == n


@pytest.mark.parametrize("k", [1, 3, 8])
def test_wrap_around_overwrites_the_oldest(script, k):
    size = 8
    rb = make_buffer(script, size)
    fill(rb, size + k)
    assert len(rb) == size
    assert rb.pos == k % size
    newest = size + k - 1
    assert_rows_equal(stored_row(rb, (k - 1) % size), transition_row(newest), "newest")
    for slot in range(size):
        latest = max(i for i in range(size + k) if i % size == slot)
        assert_rows_equal(stored_row(rb, slot), transition_row(latest), f"slot {slot}")


def test_sample_types_and_shapes(script):
    batch_size = 5
    rb = make_buffer(script, 20)
    fill(rb, 12)
    batch, weights, indices = draw(rb, script, batch_size)
    expected_shapes = {
        "observations": (batch_size, OBS_DIM),
        "actions": (batch_size, ACTION_DIM),
        "rewards": (batch_size,),
        "next_observations": (batch_size, OBS_DIM),
        "terminations": (batch_size,),
    }
    assert isinstance(batch, tuple) and set(FIELDS) <= set(batch._fields)
    for f, shape in expected_shapes.items():
        t = getattr(batch, f)
        assert isinstance(t, torch.Tensor), f
        assert t.dtype == torch.float32, f
        assert t.device.type == "cpu", f
        assert tuple(t.shape) == shape, f
    if script != UNIFORM:
        assert isinstance(weights, torch.Tensor) and weights.dtype == torch.float32
        assert tuple(weights.shape) == (batch_size,)
        assert isinstance(indices, np.ndarray) and indices.dtype == np.int64
        assert indices.shape == (batch_size,)


@pytest.mark.parametrize("n_added", [10, 29])  # partly filled; wrapped around (capacity 16)
def test_sampled_rows_are_whole_stored_transitions(script, n_added):
    capacity = 16
    rb = make_buffer(script, capacity, seed=3)
    fill(rb, n_added)
    stored = set(range(max(0, n_added - capacity), n_added))
    seen = set()
    for _ in range(80):
        batch, _, indices = draw(rb, script, 8)
        for b, row in enumerate(batch_rows(batch)):
            i = decode(row["observations"])
            assert i in stored
            assert_rows_equal(row, transition_row(i), f"sampled transition {i}")
            seen.add(i)
            if indices is not None:
                assert 0 <= indices[b] < len(rb)
                assert_rows_equal(row, stored_row(rb, indices[b]), f"row {b} vs slot {indices[b]}")
    assert seen == stored  # 640 draws reach every one of at most 16 stored transitions


def test_same_seed_same_samples_other_seed_other_samples(script):
    def sample_observations(seed):
        rb = make_buffer(script, 50, seed=seed)
        fill(rb, 50)
        return np.concatenate(
            [draw(rb, script, 32)[0].observations.numpy()[:, 0] for _ in range(3)]
        )

    np.testing.assert_array_equal(sample_observations(11), sample_observations(11))
    assert not np.array_equal(sample_observations(11), sample_observations(12))


def test_uniform_buffer_samples_uniformly():
    capacity, batch_size, n_batches = 20, 32, 1500
    rb = make_buffer(UNIFORM, capacity, seed=5)
    fill(rb, capacity + 7)  # wrapped: all slots are candidates
    counts = np.zeros(capacity)
    for _ in range(n_batches):
        batch, indices = rb.sample(batch_size)
        for i in batch.observations.numpy()[:, 0]:
            counts[int(round(i)) % capacity] += 1
    assert chi_square_p(counts, np.full(capacity, 1 / capacity)) > P_THRESHOLD


def test_uniform_buffer_samples_only_the_filled_part():
    rb = make_buffer(UNIFORM, 100, seed=1)
    fill(rb, 3)
    ids = np.concatenate([rb.sample(32)[0].observations.numpy()[:, 0] for _ in range(20)])
    assert set(np.round(ids).astype(int)) == {0, 1, 2}


# --------------------------------------------------------------------------- PER buffers


def test_initial_probabilities_follow_max_priority(per_script):
    """Fresh transitions all have priority 1.0 (proportional: uniform; rank: ties by slot)."""
    rb, model = make_per(per_script, 32, 12)
    assert_probabilities(rb, model)


@pytest.mark.parametrize("alpha", [0.5, 1.0, 1.7])
@pytest.mark.parametrize("as_torch", [False, True])
def test_probabilities_follow_the_formula_after_updates(per_script, alpha, as_torch):
    capacity, n = 40, 25
    rb, model = make_per(per_script, capacity, n, alpha=alpha)
    rng = np.random.default_rng(7)
    indices = rng.permutation(n)[:20]
    td = rng.normal(0.0, 2.0, size=indices.size)  # some negative: priority uses |td|
    update_both(rb, model, indices, td, as_torch=as_torch)
    assert_probabilities(rb, model)


def test_default_alpha_and_eps(per_script):
    rb, model = make_per(per_script, 30, 30)  # no alpha / eps given
    td = np.linspace(-3.0, 2.0, 30)  # includes 0 (proportional: p = eps)
    td[np.argmin(np.abs(td))] = 0.0
    update_both(rb, model, np.arange(30), td)
    assert_probabilities(rb, model)


def test_proportional_eps_is_added_to_abs_td():
    eps = 0.25
    rb, model = make_per(PROPORTIONAL, 10, 10, alpha=0.8, eps=eps)
    td = np.array([0.0, -0.0, 1.0, -1.0, 2.0, 0.5, -0.5, 3.0, 0.0, 4.0])
    update_both(rb, model, np.arange(10), td)
    assert_probabilities(rb, model)
    p = buffer_probabilities(rb)
    # zero-error transitions stay sampleable, with probability eps^alpha / sum
    assert p[0] > 0 and np.isclose(p[0] / p[2], (eps / (1 + eps)) ** 0.8)


@pytest.mark.parametrize("alpha", [6.5, 7.8])
def test_proportional_zero_error_keeps_eps_alpha_under_flush_to_zero(alpha):
    """The scripts run with flush-to-zero on. In float32, (0 + 1e-6)^6.5 ~ 1e-39 is a denormal
    and becomes 0, so that transition would never be replayed again; in float64 it is not."""
    rb = make_buffer(PROPORTIONAL, 4, alpha=alpha, eps=DEFAULT_EPS)
    fill(rb, 4)
    flush = torch.set_flush_denormal(True)
    assert flush, "test design: this CPU cannot flush denormals"
    try:
        rb.update_priorities(np.arange(4), torch.tensor([0.0, 1.0, 2.0, 3.0]))
    finally:
        torch.set_flush_denormal(False)
    leaf = float(rb.priorities[np.array([0])][0])
    assert leaf > 0 and np.isclose(leaf, DEFAULT_EPS**alpha, rtol=1e-12)


def test_new_transitions_enter_at_the_running_max_priority(per_script):
    capacity, n = 20, 10
    rb, model = make_per(per_script, capacity, n)
    td = np.full(n, 0.1)
    td[0] = 5.0
    update_both(rb, model, np.arange(n), td)
    rb.add(*transition(n))
    model.add()
    assert_probabilities(rb, model)
    p = buffer_probabilities(rb)
    # the newest ties with slot 0 (|td| = 5) and beats everything else
    assert np.all(p[n] > p[1:n])
    # lower the transition that set the maximum: the running max must not follow it
    update_both(rb, model, [0], [0.1])
    rb.add(*transition(n + 1))
    model.add()
    assert_probabilities(rb, model)
    p = buffer_probabilities(rb)
    assert np.all(p[n + 1] > p[:n])  # still at priority 5, above every lowered transition
    assert {n, n + 1} == set(np.argsort(p)[-2:])  # the two newest are the two most probable


def test_overwritten_slot_gets_the_max_priority_again(per_script):
    capacity = 8
    rb, model = make_per(per_script, capacity, capacity)
    td = np.full(capacity, 0.5)
    td[3] = 3.0
    update_both(rb, model, np.arange(capacity), td)
    update_both(rb, model, [0, 3], [0.2, 0.2])  # slot 0 low; the max 3.0 is gone from the buffer
    rb.add(*transition(capacity))  # overwrites slot 0
    model.add()
    assert len(rb) == capacity and rb.pos == 1
    assert_rows_equal(stored_row(rb, 0), transition_row(capacity), "overwritten slot")
    assert_probabilities(rb, model)
    p = buffer_probabilities(rb)
    assert p[0] == p.max() and p[0] > p[1]


def test_alpha_zero_gives_uniform_probabilities_and_unit_weights(per_script):
    n = 13
    rb, model = make_per(per_script, 20, n, alpha=0.0)
    update_both(rb, model, np.arange(n), np.random.default_rng(0).normal(size=n))
    np.testing.assert_allclose(buffer_probabilities(rb), np.full(n, 1 / n), rtol=1e-12)
    for beta in (0.4, 1.0):
        _, weights, _ = rb.sample(8, beta)
        assert torch.all(weights == 1.0)


@pytest.mark.parametrize("beta", [0.0, 0.4, 0.75, 1.0])
def test_importance_weights_follow_the_formula(per_script, beta):
    capacity, n = 64, 30  # partly filled (N cancels in the normalised weights, so it is untestable)
    rb, model = make_per(per_script, capacity, n, alpha=0.9, seed=2)
    update_both(rb, model, np.arange(n), np.random.default_rng(4).exponential(1.0, size=n))
    probs = np.asarray(buffer_probabilities(rb), dtype=np.float64)
    for _ in range(10):
        _, weights, indices = rb.sample(16, beta)
        raw = (len(rb) * probs[indices]) ** (-beta)
        expected = raw / raw.max()
        np.testing.assert_allclose(weights.numpy(), expected, rtol=1e-5, atol=0)
        assert weights.max().item() == 1.0


def test_sampling_frequencies_match_probabilities(per_script):
    capacity, n, batch_size, n_batches = 32, 16, 32, 1500
    rb, model = make_per(per_script, capacity, n, seed=9)
    update_both(rb, model, np.arange(n), np.random.default_rng(3).uniform(0.1, 3.0, size=n))
    assert_probabilities(rb, model)
    counts = np.bincount(
        sampled_indices(rb, per_script, n_batches, batch_size).ravel(), minlength=n
    )
    assert counts.shape == (n,)  # nothing outside the filled part
    assert chi_square_p(counts, model.probabilities()) > P_THRESHOLD


def test_priorities_updated_from_sampled_indices(per_script):
    """The training-loop flow: sample, compute TD errors, update those slots."""
    capacity, n = 50, 50
    rb, model = make_per(per_script, capacity, n + 7, seed=4)  # wrapped
    td_of_slot = np.random.default_rng(8).normal(0.0, 1.5, size=capacity)  # same td for duplicates
    for _ in range(5):
        _, _, indices = rb.sample(16, 0.5)
        update_both(rb, model, indices, td_of_slot[indices], as_torch=True)
        assert_probabilities(rb, model)


def test_stratified_equal_probabilities_give_one_draw_per_transition(per_script):
    """alpha = 0 and N = B: each of the B equal-probability segments holds exactly one
    transition, so every batch contains every transition exactly once (a multinomial
    sampler would repeat some in almost every batch)."""
    n = batch_size = 16
    rb, model = make_per(per_script, n, n, alpha=0.0, seed=6)
    update_both(rb, model, np.arange(n), np.random.default_rng(1).normal(size=n))
    for row in sampled_indices(rb, per_script, 50, batch_size):
        np.testing.assert_array_equal(np.sort(row), np.arange(n))


@pytest.mark.parametrize(
    "script_name,alpha,td",
    [
        (PROPORTIONAL, 1.0, [1.0, 1.0, 1.0, 100.0, 1.0, 1.0, 1.0, 1.0]),
        (RANK, 3.0, [0.5, 0.7, 0.9, 9.0, 0.4, 0.3, 0.8, 0.6]),
    ],
)
def test_stratified_sampling_bounds_per_batch_counts(script_name, alpha, td):
    """With one draw from each of B equal-probability segments, a transition whose
    probability mass is p covers an interval of length L = p*B segments, so each batch
    picks it at least floor(L) - 1 and at most ceil(L) + 1 times."""
    n, batch_size, n_batches = len(td), 32, 300
    rb, model = make_per(script_name, n, n, alpha=alpha, seed=12)
    update_both(rb, model, np.arange(n), td)
    assert_probabilities(rb, model)
    lengths = model.probabilities() * batch_size
    lo = np.maximum(np.floor(lengths) - 1, 0)
    hi = np.ceil(lengths) + 1
    dominant = int(np.argmax(lengths))
    # test design: independent (multinomial) draws would break the dominant bound
    binom = stats.binom(batch_size, lengths[dominant] / batch_size)
    p_inside = binom.cdf(hi[dominant]) - binom.cdf(lo[dominant] - 1)
    assert p_inside**n_batches < P_THRESHOLD
    for row in sampled_indices(rb, script_name, n_batches, batch_size):
        counts = np.bincount(row, minlength=n)
        assert np.all(counts >= lo) and np.all(counts <= hi), (counts, lengths)


def test_same_seed_same_indices(per_script):
    def indices(seed):
        rb, model = make_per(per_script, 40, 40, seed=seed)
        update_both(rb, model, np.arange(40), np.linspace(0.1, 4.0, 40))
        return sampled_indices(rb, per_script, 5, 32)

    np.testing.assert_array_equal(indices(21), indices(21))
    assert not np.array_equal(indices(21), indices(22))


def test_probabilities_cover_only_stored_transitions(per_script):
    rb, _ = make_per(per_script, 100, 7)
    p = buffer_probabilities(rb)
    assert len(p) == len(rb) == 7
    assert math.isclose(float(np.sum(p)), 1.0, rel_tol=1e-9)
