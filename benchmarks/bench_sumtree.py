"""Time one PER step (stratified sample of B, then update of those B indices with new priorities).

Compares sumtree.SumTree with a plain pure-Python segment tree (the yardstick) and reports
RankedPriorities beside it. Prints the bars of benchmarks/README.md with PASS/FAIL and always
exits 0.

    python -m benchmarks.bench_sumtree
"""

import json
import statistics
import time

import numpy as np

from plots import provenance
from sumtree import RankedPriorities, SumTree

CASES = [(10_000, 32), (1_000_000, 256)]
BARS = {(10_000, 32): 0.5, (1_000_000, 256): 0.1}  # max SumTree / pure-Python time
ALPHA = 0.7
REPEATS = 5
MIN_REPEAT_SECONDS = 0.25
WARMUP_STEPS = 5


class PurePythonSumTree:
    """List-based binary sum tree, one Python loop iteration per tree level and per element."""

    def __init__(self, priorities):
        self.size = 1 << (len(priorities) - 1).bit_length()
        self.tree = [0.0] * (2 * self.size)
        self.tree[self.size : self.size + len(priorities)] = priorities
        for k in range(self.size - 1, 0, -1):
            self.tree[k] = self.tree[2 * k] + self.tree[2 * k + 1]

    def update(self, index, priority):
        tree = self.tree
        k = index + self.size
        tree[k] = priority
        k //= 2
        while k:
            tree[k] = tree[2 * k] + tree[2 * k + 1]
            k //= 2

    def find(self, value):
        tree, k, end = self.tree, 2, 2 * self.size  # k: the left child of the node it is at
        while k < end:
            if value >= tree[k] and tree[k + 1] > 0:
                value -= tree[k]
                k += 1
            k *= 2
        return k // 2 - self.size

    def sample(self, uniforms):
        """Stratified: uniforms[j] in [0, 1) places draw j in the j-th of len(uniforms) slices."""
        total = self.tree[1]
        segment = total / len(uniforms)
        return [self.find(min((j + u) * segment, total)) for j, u in enumerate(uniforms)]


def mean_step_seconds(step):
    """Mean time of step() over a run of at least MIN_REPEAT_SECONDS (and 10 steps)."""
    steps, start = 0, time.perf_counter()
    while True:
        step()
        steps += 1
        elapsed = time.perf_counter() - start
        if elapsed >= MIN_REPEAT_SECONDS and steps >= 10:
            return elapsed / steps


def seconds_per_step(steps):
    """Median over REPEATS for each named step. The contenders take turns, repeat by repeat, so
    that load from other processes on the machine affects them alike."""
    for step in steps.values():
        for _ in range(WARMUP_STEPS):
            step()
    means = {name: [] for name in steps}
    for _ in range(REPEATS):
        for name, step in steps.items():
            means[name].append(mean_step_seconds(step))
    return {name: statistics.median(values) for name, values in means.items()}


def sumtree_step(tree, batch_size, rng):
    def step():
        indices = tree.sample(batch_size, rng)
        tree.update(indices, rng.random(batch_size))

    return step


def ranked_step(ranked, batch_size, rng):
    def step():
        indices, _ = ranked.sample(batch_size, rng)
        ranked.update(indices, rng.random(batch_size))

    return step


def pure_python_step(tree, batch_size, rng):
    def step():
        indices = tree.sample(rng.random(batch_size).tolist())
        for index, priority in zip(indices, rng.random(batch_size).tolist()):
            tree.update(index, priority)

    return step


def check_yardstick(yardstick, tree, rng):
    # same pairwise sums in the same order, so the searches must agree exactly
    values = rng.uniform(0, tree.total, 100)
    assert [yardstick.find(v) for v in values] == tree.find(values).tolist(), "yardstick is broken"


def measure(n, batch_size):
    rng = np.random.default_rng(0)
    priorities = rng.random(n)
    tree = SumTree(n)
    tree.update(np.arange(n), priorities)
    yardstick = PurePythonSumTree(priorities.tolist())
    check_yardstick(yardstick, tree, rng)
    ranked = RankedPriorities(n, ALPHA)
    ranked.update(np.arange(n), priorities)
    return seconds_per_step(
        {
            "sumtree": sumtree_step(tree, batch_size, rng),
            "python": pure_python_step(yardstick, batch_size, rng),
            "ranked": ranked_step(ranked, batch_size, rng),
        }
    )


def main():
    print(f"provenance: {json.dumps(provenance.record(['ddpg_per_proportional']))}")
    print(
        "PER step = stratified sample of B + update of those B indices; "
        f"median of {REPEATS} repeats, >= {MIN_REPEAT_SECONDS}s each\n"
    )
    print(
        f"{'N':>10} {'B':>5} {'SumTree':>12} {'pure-Python':>13} {'ratio':>8} "
        f"{'Ranked':>12} {'Ranked/SumTree':>15}"
    )
    results = {}
    for n, batch_size in CASES:
        t = results[n, batch_size] = measure(n, batch_size)
        print(
            f"{n:>10,} {batch_size:>5} {t['sumtree'] * 1e6:>9.1f} us {t['python'] * 1e6:>10.1f} us "
            f"{t['sumtree'] / t['python']:>7.3f}x {t['ranked'] * 1e6:>9.1f} us "
            f"{t['ranked'] / t['sumtree']:>14.2f}x"
        )
    print("\nBars (SumTree time / pure-Python time):")
    for (n, batch_size), bar in BARS.items():
        t = results[n, batch_size]
        ratio = t["sumtree"] / t["python"]
        verdict = "PASS" if ratio <= bar else "FAIL"
        print(f"  N={n:>9,} B={batch_size:>3}: {ratio:.3f} <= {bar}  {verdict}")


if __name__ == "__main__":
    main()
