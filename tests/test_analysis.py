"""Tests of plots/: the estimators against hand computations and rliable's definitions, the
pooling rules, the results table on synthetic run folders with known numbers, the command's bad
input, and the teaching figure's formulas."""

import csv
import json
import os
import pathlib
import subprocess
import sys
import types

import numpy as np
import pytest
import scipy.stats

from plots import analyze, figures, measures, per_sampling
from plots.estimators import (
    average_probability_of_improvement,
    iqm,
    pooled_iqm,
    probability_of_improvement,
    stratified_bootstrap_ci,
)
from plots.run_folders import pool_runs

REPO = pathlib.Path(__file__).resolve().parent.parent
PLOTS = REPO / "plots"

ENV = "InvertedPendulum-v5"  # threshold 900
TOTAL, EVAL_EVERY, EPISODE = 5000, 1000, 100  # 5 evaluations, 50 episodes of 100 steps


# ---------------------------------------------------------------- estimators


@pytest.mark.parametrize("n", [1, 2, 3, 4, 5, 7, 8, 10, 13])
def test_iqm_is_scipy_trim_mean(n):
    scores = np.random.default_rng(n).normal(size=(n, 3))
    assert iqm(scores) == pytest.approx(scipy.stats.trim_mean(scores, 0.25, axis=None))
    assert iqm(scores, axis=0) == pytest.approx(scipy.stats.trim_mean(scores, 0.25, axis=0))


def test_iqm_by_hand():
    assert iqm([1, 2, 3, 4, 5, 6, 7, 8]) == 4.5  # mean of 3, 4, 5, 6
    assert iqm([1, 2, 3, 100]) == 2.5  # one cut at each end
    assert iqm([1, 2, 30]) == 11.0  # n < 4: the plain mean


def test_pooled_iqm_is_rliable_aggregate_iqm():
    # rliable: trim_mean(scores, 0.25, axis=None) on a (runs x tasks) matrix
    scores = np.array([[1.0, 10.0], [2.0, 20.0], [3.0, 30.0], [4.0, 40.0]])
    tasks = [scores[:, 0], scores[:, 1]]
    # sorted: 1 2 3 4 10 20 30 40, cut 2 at each end: mean of 3, 4, 10, 20
    assert pooled_iqm(tasks) == pytest.approx(9.25)
    assert pooled_iqm(tasks) == pytest.approx(scipy.stats.trim_mean(scores, 0.25, axis=None))


def test_probability_of_improvement_by_hand():
    # pairs of x = [3, 4] and y = [1, 2, 3]: 3 beats 1 and 2, ties 3; 4 beats all three
    assert probability_of_improvement([3, 4], [1, 2, 3]) == pytest.approx(5.5 / 6)
    assert probability_of_improvement([1, 2, 3], [2, 2]) == pytest.approx(3 / 6)
    assert probability_of_improvement([5, 6], [1, 2]) == 1.0
    assert probability_of_improvement([1, 2], [5, 6]) == 0.0
    assert probability_of_improvement([4, 1, 2], [4, 1, 2]) == 0.5  # rliable's identical case


def test_probability_of_improvement_is_mann_whitney_u_over_nm():
    rng = np.random.default_rng(1)
    for n, m in [(3, 5), (10, 10), (5, 2)]:
        x, y = rng.integers(0, 4, size=n), rng.integers(0, 4, size=m)  # with ties
        u = scipy.stats.mannwhitneyu(x, y, alternative="greater").statistic
        assert probability_of_improvement(x, y) == pytest.approx(u / (n * m))


def test_average_probability_of_improvement_weighs_tasks_equally():
    tasks_x = [np.array([5.0, 6.0]), np.array([0.0, 1.0, 2.0])]
    tasks_y = [np.array([1.0, 2.0]), np.array([1.0, 1.0])]
    # task 1: 1; task 2: pairs (0,1) 0, (1,1) 1/2, (2,1) 1, twice each: 3/6
    assert average_probability_of_improvement(tasks_x, tasks_y) == pytest.approx(0.75)


def test_bootstrap_of_two_values_by_hand():
    # two runs, 0 and 1: a resample's mean is 0 (p = 1/4), 1/2 (p = 1/2) or 1 (p = 1/4), so the
    # 2.5% and 97.5% quantiles are 0 and 1
    point, low, high = stratified_bootstrap_ci(pooled_iqm, [np.array([0.0, 1.0])], reps=4000)
    assert (point, low, high) == (0.5, 0.0, 1.0)


def test_every_table_writes_an_interval_in_one_format():
    assert measures.cell((4833.72, 1053.8, 12000.0), digits=1) == "4,833.7 [1,053.8, 12,000.0]"
    assert measures.cell((0.5, 0.25, 0.75), digits=2) == "0.50 [0.25, 0.75]"
    assert measures.cell((1234.0, np.nan, np.nan)) == "1,234 (no CI: 1 seed)"
    assert measures.cell(None) == "n/a"


def test_bootstrap_is_stratified_over_tasks():
    # each resample keeps three runs of each task, so the pooled values are always 0 0 0 1 1 1
    # and their IQM always 1/2; a bootstrap over all six runs together would vary
    tasks = [np.zeros(3), np.ones(3)]
    assert stratified_bootstrap_ci(pooled_iqm, tasks, reps=500) == (0.5, 0.5, 0.5)


def test_bootstrap_resamples_each_algorithm_on_its_own():
    x, y = [np.array([5.0, 6.0, 7.0])], [np.array([1.0, 2.0])]
    estimate = stratified_bootstrap_ci(average_probability_of_improvement, x, y, reps=300)
    assert estimate == (1.0, 1.0, 1.0)


def test_bootstrap_curve_band_is_pointwise_and_reproducible():
    curves = np.array([[0.0, 1.0, 5.0], [0.0, 3.0, 5.0], [0.0, 2.0, 5.0]])
    point, low, high = stratified_bootstrap_ci(pooled_iqm, [curves], reps=1000, seed=3)
    np.testing.assert_allclose(point, [0.0, 2.0, 5.0])
    assert low[0] == high[0] == 0.0 and low[2] == high[2] == 5.0
    assert 1.0 <= low[1] < 2.0 < high[1] <= 3.0
    again = stratified_bootstrap_ci(pooled_iqm, [curves], reps=1000, seed=3)
    np.testing.assert_array_equal(low, again[1])


@pytest.mark.parametrize("tasks", [1, 2, 5])
def test_a_figures_title_fits_its_width(tasks, monkeypatch, tmp_path):
    # A figure of one task is 5 inches wide: the titles of both figures ran off both sides of it.
    saved = []
    monkeypatch.setattr(figures, "save", lambda fig, path: saved.append(fig))
    steps, curves = np.array([0.0, 1.0, 2.0]), np.array([[0.0, 1.0, 1.0], [0.0, 0.0, 1.0]])
    env_ids = [f"Task{i}-v0" for i in range(tasks)]
    reached = {env_id: (1, {"ddpg_uniform": (steps, curves)}) for env_id in env_ids}
    figures.threshold_reached(reached, measures.VARIANTS, tmp_path / "t.png", 50, 0)
    pools = {env_id: {"ddpg_uniform": ["run 1", "run 2"]} for env_id in env_ids}
    monkeypatch.setattr(figures, "episode_curves", lambda runs: (steps, curves))
    monkeypatch.setattr(figures, "step_curves", lambda runs: (steps, curves))
    figures.learning_curves(pools, {}, measures.VARIANTS, tmp_path / "l.png", 50, 0)
    assert len(saved) == 2
    for fig in saved:
        box = fig._suptitle.get_window_extent(fig.canvas.get_renderer())
        assert 0 <= box.x0 and box.x1 <= fig.bbox.width
        figures.plt.close(fig)


# ---------------------------------------------------------------- synthetic run folders


def write_csv(path, columns):
    """columns: {name: list of values}, None for an empty cell."""
    names = list(columns)
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(names)
        for row in zip(*columns.values()):
            writer.writerow(["" if value is None else value for value in row])


def make_run(
    root, script, seed, returns, *, env_id=ENV, blob="b1", dirty=False, provenance=True, **flags
):
    """A finished run of env_id: constant diagnostics, 100-step episodes, evaluation `returns`."""
    total = flags.pop("total_timesteps", TOTAL)
    unix_time = flags.pop("unix_time", 1000 + seed)
    path = os.path.join(root, f"{env_id}__{script}__{seed}__{unix_time}")
    os.makedirs(path)
    config = {"env_id": env_id, "seed": seed, "total_timesteps": total, "eval_every": EVAL_EVERY}
    config.update(runs_dir=root, threads=1, **flags)
    if provenance:
        config["provenance"] = {"git_commit": "c0", "script_blob": blob, "script_dirty": dirty}
    with open(os.path.join(path, "config.json"), "w") as f:
        json.dump(config, f)
    steps = [EVAL_EVERY * (i + 1) for i in range(len(returns))]
    write_csv(os.path.join(path, "eval.csv"), {"global_step": steps, "eval_return_mean": returns})
    episodes = list(range(EPISODE, total + 1, EPISODE))
    progress = {"global_step": episodes, "episodic_return": [1.0] * len(episodes)}
    progress["sps"] = [(step + 1) / (step * 3600 / total) for step in episodes]  # 1 h at the end
    progress["replay_age"] = [None] + [100.0 * seed] * (len(episodes) - 1)  # first: no update
    progress["replay_abs_td"] = [None] + [0.5] * (len(episodes) - 1)
    # The critic's mean Q: 10 seed, but -1000 seed once mid-run (its largest |Q|).
    progress["q_value"] = [None] + [10.0 * seed] * (len(episodes) - 1)
    progress["q_value"][len(episodes) // 2] = -1000.0 * seed
    # The critic loss: seed, but 50,000 seed once (its largest), at another episode than Q's.
    progress["qf_loss"] = [None] + [1.0 * seed] * (len(episodes) - 1)
    progress["qf_loss"][len(episodes) // 4] = 50_000.0 * seed
    if script != "ddpg_uniform":
        progress["ess"] = [None] + [20.0] * (len(episodes) - 1)
        # The running max priority, ending at 50 seed.
        progress["max_priority"] = [seed * i for i in range(1, len(episodes) + 1)]
    write_csv(os.path.join(path, "progress.csv"), progress)
    counts = {"replays": [0, 1, 2], "transitions": [10, 20, 10]}
    write_csv(os.path.join(path, "replay_counts.csv"), counts)
    return path


UNIFORM = {1: [100.0] * 5, 2: [200.0] * 5, 3: [300.0] * 5}  # never reaches 900
PROPORTIONAL = [0.0, 1000.0, 500.0, 1000.0, 1000.0]  # reaches 900 at 2000, drops once by 500
RANK = [1000.0] * 5  # reaches 900 at the first evaluation


@pytest.fixture
def sweep(tmp_path):
    """Three seeds of each variant with known curves."""
    root = str(tmp_path / "runs")
    for seed in (1, 2, 3):
        make_run(root, "ddpg_uniform", seed, UNIFORM[seed])
        make_run(root, "ddpg_per_proportional", seed, PROPORTIONAL)
        make_run(root, "ddpg_per_rank", seed, RANK)
    return root


def table_row(markdown, heading, label):
    """The cells of the row starting with `label` in the table below `heading`."""
    section = markdown.split(heading, 1)[1]
    for line in section.splitlines():
        if line.startswith(f"| {label} |"):
            return [cell.strip() for cell in line.strip("|").split("|")]
    raise AssertionError(f"no row {label!r} below {heading!r}")


def test_run_records_are_known_exactly(sweep):
    pools, refused = pool_runs([sweep])
    assert refused == []
    records = measures.records_by_task(pools)[ENV]
    proportional = records["ddpg_per_proportional"][0]
    assert proportional["final"] == pytest.approx(2500 / 3)  # mean of 500, 1000, 1000
    assert proportional["auc"] == 700.0
    assert proportional["drop"] == 100.0  # 500 below the best at one of five evaluations
    assert (proportional["steps"], proportional["episodes"]) == (2000, 20)
    assert proportional["reached"] and proportional["ess"] == 20.0
    uniform = records["ddpg_uniform"][1]
    assert (uniform["final"], uniform["auc"], uniform["drop"]) == (200.0, 200.0, 0.0)
    assert (uniform["steps"], uniform["episodes"], uniform["reached"]) == (TOTAL, 50, False)
    assert uniform["replay_age"] == 200.0 and np.isnan(uniform["ess"])


def test_results_table_on_known_runs(sweep):
    pools, refused = pool_runs([sweep])
    markdown = analyze.results_markdown(measures.in_order(pools), refused, "cmd", 200, 0)
    heading = f"### {ENV}"
    uniform = table_row(markdown, heading, "uniform")
    assert uniform[1:4] == ["3", "200 [100, 300]", "200 [100, 300]"]
    assert uniform[5:] == ["5,000 [5,000, 5,000]", "50 [50, 50]", "0/3"]
    rank = table_row(markdown, heading, "PER, rank-based")
    assert rank[1:] == [
        "3",
        "1,000 [1,000, 1,000]",
        "1,000 [1,000, 1,000]",
        "0 [0, 0]",
        "1,000 [1,000, 1,000]",
        "10 [10, 10]",
        "3/3",
    ]
    proportional = table_row(markdown, heading, "PER, proportional")
    assert proportional[2:] == [
        "833 [833, 833]",
        "700 [700, 700]",
        "100 [100, 100]",
        "2,000 [2,000, 2,000]",
        "20 [20, 20]",
        "3/3",
    ]
    improvement = table_row(markdown, "## Probability", ENV)  # proportional, listed first
    assert improvement[1:] == [
        "PER, proportional",
        "3, 3",
        "1.00 [1.00, 1.00]",
        "1.00 [1.00, 1.00]",
        "0.00 [0.00, 0.00]",  # its drop of 100 is worse than uniform's 0 in every pair
    ]
    rank_improvement = table_row(markdown, "## Probability", f"{ENV} | PER, rank-based")
    assert rank_improvement[5] == "0.50 [0.50, 0.50]"  # no drops on either side: all ties
    replayed = table_row(markdown, "## What each", f"{ENV} | PER, rank-based")
    assert replayed[2:5] == ["200 [100, 300]", "0.500 [0.500, 0.500]", "20.000 [20.000, 20.000]"]
    assert replayed[5] == "100.000 [50.000, 150.000]"  # max priority at the end: 50, 100, 150
    assert replayed[6] == "2,000 [1,000, 3,000]"  # largest |Q|: 1000, 2000, 3000
    assert table_row(markdown, "## What each", f"{ENV} | uniform")[4] == "n/a"
    assert table_row(markdown, "## What each", f"{ENV} | uniform")[5] == "n/a"
    assert table_row(markdown, "## What each", f"{ENV} | uniform")[6] == "2,000 [1,000, 3,000]"
    assert replayed[7] == "100,000 [50,000, 150,000]"  # largest critic loss: 50,000 seed
    assert "| InvertedPendulum-v5 | 900 |" in markdown
    assert f"| {ENV} | uniform | 1, 2, 3 | b1 | 3.00 |" in markdown  # an hour a run
    assert "9 runs, 9.00 core-hours in all" in markdown


def test_each_run_table_lists_every_run_with_its_own_numbers(sweep):
    pools, refused = pool_runs([sweep])
    markdown = analyze.results_markdown(measures.in_order(pools), refused, "cmd", 200, 0)
    section = markdown.split("## Each run", 1)[1].split("## Thresholds", 1)[0]
    assert sum(line.startswith(f"| {ENV} |") for line in section.splitlines()) == 9
    # episodes in the run (50 of 100 steps); final, best, AUC, drop; the first evaluation at 900:
    # step 2000, episode 20; largest |Q|; largest critic loss
    proportional = table_row(markdown, "## Each run", f"{ENV} | PER, proportional | 2")
    assert proportional[3:] == ["50", "833", "1,000", "700", "100", "2,000, 20", "2,000", "100,000"]
    uniform = table_row(markdown, "## Each run", f"{ENV} | uniform | 3")
    assert uniform[3:] == ["50", "300", "300", "300", "0", "never", "3,000", "150,000"]
    rank = table_row(markdown, "## Each run", f"{ENV} | PER, rank-based | 1")
    assert rank[3:] == ["50", "1,000", "1,000", "1,000", "0", "1,000, 10", "1,000", "50,000"]


def test_largest_skips_empty_cells_and_runs_that_do_not_log_the_column():
    run = types.SimpleNamespace(progress={"q_value": np.array([np.nan, 3.0, -7.0, 5.0])})
    assert measures.largest(run, "q_value") == 7.0  # the magnitude: a critic can run away below 0
    assert np.isnan(measures.largest(run, "qf_loss"))  # not logged
    run.progress["q_value"] = np.array([np.nan, np.nan])  # logged, but no update yet
    assert np.isnan(measures.largest(run, "q_value"))


def test_all_tasks_row_averages_only_the_tasks_with_enough_seeds(tmp_path):
    # Two tasks of 3 and 4 seeds where PER wins on the final return in every pair and in none,
    # and one where uniform has a single seed (PER 3) and PER wins: P = 0.5 over the first
    # two, 2/3 over all three (each task counts the same, whatever its seeds).
    root = str(tmp_path)
    tasks = {
        "InvertedPendulum-v5": (3, 3, 1.0),
        "Hopper-v5": (4, 4, -1.0),
        "Walker2d-v5": (3, 1, 1.0),
    }
    for env_id, (per_seeds, uniform_seeds, sign) in tasks.items():
        for seed in range(1, uniform_seeds + 1):
            make_run(root, "ddpg_uniform", seed, [100.0 * seed] * 5, env_id=env_id)
        for seed in range(1, per_seeds + 1):
            per = [100.0 * seed + sign * 1000.0] * 5
            make_run(root, "ddpg_per_proportional", seed, per, env_id=env_id)
    pools, refused = pool_runs([root])
    heading = "## Probability"
    markdown = analyze.results_markdown(measures.in_order(pools), refused, "cmd", 200, 0, 3)
    assert "| all tasks |" not in markdown
    row = table_row(markdown, heading, "all 2 tasks with 3+ seeds")
    assert row[1:4] == ["PER, proportional", "7, 7", "0.50 [0.50, 0.50]"]
    # Uniform's single seed on Walker2d: the point estimate, and no interval to pretend with.
    assert table_row(markdown, heading, "Walker2d-v5")[2:4] == ["3, 1", "1.00 (no CI: 1 seed)"]
    walker = table_row(markdown, "### Walker2d-v5", "uniform")  # the same in the task's table
    assert walker[1:3] == ["1", "100 (no CI: 1 seed)"]
    assert table_row(markdown, "### Walker2d-v5", "PER, proportional")[2] == "1,200 [1,100, 1,300]"
    markdown = analyze.results_markdown(measures.in_order(pools), refused, "cmd", 200, 0, 1)
    assert table_row(markdown, heading, "all tasks")[2:4] == ["10, 8", "0.67 [0.67, 0.67]"]
    # With only one task left to average (Hopper) there is no row over tasks at all.
    markdown = analyze.results_markdown(measures.in_order(pools), refused, "cmd", 200, 0, 4)
    assert "| all " not in markdown


def test_paper_measures_on_known_runs(sweep):
    make_run(sweep, "ddpg_uniform", 4, [0.0, 250.0, 800.0, 50.0, 0.0])  # mean: 350 at 3000
    pools, refused = pool_runs([sweep])
    markdown = analyze.results_markdown(measures.in_order(pools), refused, "cmd", 200, 0)
    heading = "## The paper's measures"
    # Max average return: the mean across seeds (not the IQM), its first maximum, 10 episodes
    # finished per 1000 steps; episodes in the run: 50 of 100 steps. No uniform seed reaches
    # 900, so its episodes to 900 are its budget, and the ratio to PER's is no result.
    assert table_row(markdown, heading, f"{ENV} | uniform")[2:] == [
        "350",
        "3,000",
        "30",
        "50 [50, 50]",
        "n/a",
    ]
    proportional = table_row(markdown, heading, f"{ENV} | PER, proportional")
    assert proportional[2:6] == ["1,000", "2,000", "20", "50 [50, 50]"]
    assert proportional[6] == "n/a: 3 of 3 PER runs and 0 of 4 uniform runs reached it"
    rank = table_row(markdown, heading, f"{ENV} | PER, rank-based")
    assert rank[2:] == ["1,000", "1,000", "10", "50 [50, 50]", proportional[6]]


def test_the_papers_numbers_stand_beside_the_variant_they_compare_with(sweep, monkeypatch):
    markdown = analyze.results_markdown(measures.in_order(pool_runs([sweep])[0]), [], "c", 200, 0)
    heading = "## The paper's numbers"
    assert "None of these tasks is in the paper's Table 1." in markdown.split(heading, 1)[1]
    # Each run finishes 50 episodes: it trained as long as a maximum at episode 50, not at 51.
    paper = {"per": (900, 51), "ddpg": (4500, 50), "per_average": 300}
    monkeypatch.setitem(measures.PAPER, ENV, paper)
    markdown = analyze.results_markdown(measures.in_order(pool_runs([sweep])[0]), [], "c", 200, 0)
    assert table_row(markdown, heading, f"{ENV} | uniform")[2:] == ["4,500", "50", "3/3", "n/a"]
    for variant in ("PER, proportional", "PER, rank-based"):
        assert table_row(markdown, heading, f"{ENV} | {variant}")[2:] == ["900", "51", "0/3", "300"]


def test_episode_ratio_interval_resamples_both_variants(tmp_path):
    root = str(tmp_path)
    for seed, returns in [(1, [0.0, 1000.0, 1000.0, 1000.0, 1000.0]), (2, [1000.0] * 5)]:
        make_run(root, "ddpg_per_rank", seed, returns)  # 20 and 10 episodes to 900
        make_run(root, "ddpg_uniform", seed, [0.0] * (2 + seed) + [1000.0] * (3 - seed))
    pools, _ = pool_runs([root])  # uniform: 40 and 50 episodes
    markdown = analyze.results_markdown(measures.in_order(pools), [], "cmd", 2000, 0)
    ratio = table_row(markdown, "## The paper's measures", f"{ENV} | PER, rank-based")[-1]
    # 15 / 45 at the point; a resample's ratio lies between 10 / 50 and 20 / 40.
    assert ratio.startswith("0.33 [") and ratio != "0.33 [0.33, 0.33]"
    low, high = map(float, ratio[6:-1].split(", "))
    assert 0.2 <= low < 1 / 3 < high <= 0.5


def reach_runs(root, script, first_reaches):
    """One run per entry: it first reaches 900 at that evaluation (1 to 5), or never (None)."""
    for seed, first in enumerate(first_reaches, start=1):
        returns = [0.0] * 5 if first is None else [0.0] * (first - 1) + [1000.0] * (6 - first)
        make_run(root, script, seed, returns)


@pytest.mark.parametrize(
    "per, uniform, ratio",
    [
        # 10 episodes an evaluation; a run that never reaches 900 counts as its 50 episodes.
        ([1, 1, 1, 1], [1, 1, 1, 1], "1.00 [1.00, 1.00]"),  # all reach it: an estimate
        ([2, 2, 2, None], [1, 1, 1, 1], "≥ 2.00"),  # IQM of 20 20 20 50, over 10
        ([1, 1, 1, 1], [2, 2, 2, None], "≤ 0.50"),
        ([2, 2, 2, None], [1, 1, 1, None], "n/a: 3 of 4 PER runs and 3 of 4 uniform runs reached it"),
        ([2, None, None, None], [1] * 4, "n/a: 1 of 4 PER runs and 4 of 4 uniform runs reached it"),
        ([1] * 4, [5, None, None, None], "n/a: 4 of 4 PER runs and 1 of 4 uniform runs reached it"),
    ],
)  # fmt: skip
def test_episode_ratio_says_what_it_is_where_runs_never_reached_the_threshold(
    tmp_path, per, uniform, ratio
):
    root = str(tmp_path)
    reach_runs(root, "ddpg_per_rank", per)
    reach_runs(root, "ddpg_uniform", uniform)
    pools, refused = pool_runs([root])
    markdown = analyze.results_markdown(measures.in_order(pools), refused, "cmd", 500, 0)
    assert table_row(markdown, "## The paper's measures", f"{ENV} | PER, rank-based")[-1] == ratio


def test_reached_table_and_curves_count_the_runs_that_reached_the_threshold_by_then(tmp_path):
    root = str(tmp_path)
    reach_runs(root, "ddpg_uniform", [1, 2, 4, None])  # at steps 1000, 2000, 4000, never
    pools, refused = pool_runs([root])
    pools = measures.in_order(pools)
    markdown = analyze.results_markdown(pools, refused, "cmd", 2000, 0)
    # By 1250, 2500, 3750 and 5000 steps: 1, 2, 2 and 3 of the 4 runs; the run that never
    # reached it does not count at the end, though its budget is 5000 steps. The intervals
    # are the 2.5% and 97.5% quantiles of the fraction in 4 draws with replacement.
    assert table_row(markdown, "## Reaching the threshold", ENV)[2:] == [
        "4",
        "0.25 [0.00, 0.75]",
        "0.50 [0.00, 1.00]",
        "0.50 [0.00, 1.00]",
        "0.75 [0.25, 1.00]",
    ]
    threshold, curves = analyze.reach_curves(pools, measures.records_by_task(pools))[ENV]
    steps, reached = curves["ddpg_uniform"]
    assert threshold == 900
    np.testing.assert_array_equal(steps, [0, 1000, 2000, 3000, 4000, 5000])
    np.testing.assert_array_equal(reached.mean(axis=0), [0, 0.25, 0.5, 0.5, 0.75, 0.75])


def test_the_readme_points_to_the_thresholds_instead_of_copying_them():
    readme = (PLOTS / "README.md").read_text()
    assert "`THRESHOLDS` in `plots/measures.py`" in readme
    for env_id in measures.THRESHOLDS:
        assert f"| {env_id} |" not in readme


def test_variants_run_with_different_flags_are_flagged(sweep, tmp_path):
    assert analyze.flag_warnings(measures.in_order(pool_runs([sweep])[0])) == []
    root = str(tmp_path / "mixed")
    for seed in (1, 2):
        make_run(root, "ddpg_uniform", seed, [1.0] * 5, gamma=0.99)
        make_run(root, "ddpg_per_rank", seed, [1.0] * 5, gamma=0.9, alpha=0.7)
    pools, refused = pool_runs([root])
    warning = f"{ENV}: the variants ran with different flags: gamma uniform=0.99, "
    warning += "PER, rank-based=0.9"
    assert analyze.flag_warnings(measures.in_order(pools)) == [warning]  # alpha: PER's own
    markdown = analyze.results_markdown(measures.in_order(pools), refused, "cmd", 100, 0)
    assert f"**Not like for like.** {warning}" in markdown
    result = analyze_command(root, "--out", str(tmp_path / "out"))
    assert result.returncode == 0 and result.stderr.splitlines() == [f"warning: {warning}"]


# ---------------------------------------------------------------- pooling rules


def refusals(root, **kwargs):
    """{run folder name: reason} of the refused runs."""
    _, refused = pool_runs([root], **kwargs)
    return {os.path.basename(path): reason for path, reason in refused}


def test_pooling_refuses_dirty_incomplete_and_unprovenanced_runs(sweep):
    dirty = make_run(sweep, "ddpg_uniform", 4, [1.0] * 5, dirty=True)
    short = make_run(sweep, "ddpg_uniform", 5, [1.0] * 4)  # stops at 4000 of 5000
    bare = make_run(sweep, "ddpg_uniform", 6, [1.0] * 5, provenance=False)
    no_sps = make_run(sweep, "ddpg_uniform", 7, [1.0] * 5)
    write_csv(os.path.join(no_sps, "progress.csv"), {"global_step": [100], "episodic_return": [1]})
    refused = refusals(sweep)
    assert set(refused) == {os.path.basename(p) for p in (dirty, short, bare, no_sps)}
    assert (
        "progress.csv lacks one of the columns global_step, sps"
        in refused[os.path.basename(no_sps)]
    )
    assert "script_dirty" in refused[os.path.basename(dirty)]
    assert "incomplete" in refused[os.path.basename(short)]
    # Beside runs with provenance, a run without is not pooled with them.
    assert refused[os.path.basename(bare)] == (
        "no provenance, and runs with provenance are used (kept: 3 runs)"
    )


def test_pooling_keeps_the_largest_group_of_one_blob_and_one_set_of_flags(sweep):
    other_blob = make_run(sweep, "ddpg_per_rank", 4, RANK, blob="b2")
    other_flags = make_run(sweep, "ddpg_per_rank", 5, RANK, batch_size=64)
    refused = refusals(sweep)
    assert "ddpg_per_rank.py b2 differs from b1" in refused[os.path.basename(other_blob)]
    assert "flags differ: batch_size=64" in refused[os.path.basename(other_flags)]
    pools, _ = pool_runs([sweep])
    assert [run.seed for run in pools[ENV]["ddpg_per_rank"]] == [1, 2, 3]


def test_runs_in_progress_below_an_underscore_folder_are_not_read(sweep):
    make_run(os.path.join(sweep, "_running", "x"), "ddpg_uniform", 4, [1.0] * 2)  # unfinished
    assert refusals(sweep) == {}
    assert [run.seed for run in pool_runs([sweep])[0][ENV]["ddpg_uniform"]] == [1, 2, 3]


def test_pooling_breaks_a_tie_by_the_newest_run_and_keeps_one_run_a_seed(tmp_path):
    root = str(tmp_path)
    old = make_run(root, "ddpg_uniform", 1, [1.0] * 5, blob="old", unix_time=10)
    make_run(root, "ddpg_uniform", 2, [1.0] * 5, blob="new", unix_time=20)
    again = make_run(root, "ddpg_uniform", 2, [1.0] * 5, blob="new", unix_time=30)
    refused = refusals(root)
    assert set(refused) == {os.path.basename(old), f"{ENV}__ddpg_uniform__2__20"}
    assert "newer" in refused[f"{ENV}__ddpg_uniform__2__20"]
    pools, _ = pool_runs([root])
    assert [run.path for run in pools[ENV]["ddpg_uniform"]] == [again]


# ---------------------------------------------------------------- the command


def analyze_command(*args):
    command = [sys.executable, "-m", "plots", "analyze", *args, "--reps", "100"]
    return subprocess.run(command, capture_output=True, text=True, timeout=60, cwd=REPO)


def test_command_writes_the_table_and_figures_and_names_refused_runs(sweep, tmp_path):
    dirty = make_run(sweep, "ddpg_uniform", 4, [1.0] * 5, dirty=True)
    out = tmp_path / "out"
    result = analyze_command(sweep, "--out", str(out), "--diagnostics-env", ENV)
    assert result.returncode == 0, result.stderr
    assert result.stderr.splitlines() == [
        f"skip {dirty}: " + refusals(sweep)[os.path.basename(dirty)]
    ]
    assert {p.name for p in out.iterdir()} == {
        "results.md",
        "learning_curves.png",
        "threshold_reached.png",
        "replay_diagnostics.png",
    }
    assert "| PER, rank-based | 3 | 1,000 [1,000, 1,000] |" in (out / "results.md").read_text()


def test_env_ids_keep_only_those_tasks(sweep, tmp_path):
    make_run(sweep, "ddpg_uniform", 1, [5.0] * 5, env_id="Hopper-v5")
    make_run(sweep, "ddpg_per_rank", 1, [5.0] * 5, env_id="Hopper-v5")
    out = tmp_path / "out"
    result = analyze_command(sweep, "--out", str(out), "--env-ids", "Hopper-v5")
    assert result.returncode == 0, result.stderr
    markdown = (out / "results.md").read_text()
    assert "### Hopper-v5" in markdown and f"### {ENV}" not in markdown
    assert f"| {ENV} | uniform |" not in markdown  # in no table of runs either


@pytest.mark.parametrize(
    "case", ["missing folder", "no runs", "all refused", "bad env", "min seeds 0", "absent task"]
)
def test_command_exits_2_with_one_line_on_bad_input(case, tmp_path):
    root = str(tmp_path / "runs")
    os.makedirs(root)
    args = [root]
    if case == "missing folder":
        args = [str(tmp_path / "nowhere")]
    if case == "all refused":
        make_run(root, "ddpg_uniform", 1, [1.0] * 2)
    if case == "bad env":
        make_run(root, "ddpg_uniform", 1, [1.0] * 5)
        args += ["--diagnostics-env", "Nope-v0"]
    if case == "min seeds 0":
        make_run(root, "ddpg_uniform", 1, [1.0] * 5)
        args += ["--min-seeds", "0"]
    if case == "absent task":
        make_run(root, "ddpg_uniform", 1, [1.0] * 5)
        args += ["--env-ids", ENV, "Hopper-v5"]
    result = analyze_command(*args, "--out", str(tmp_path / "out"))
    lines = result.stderr.splitlines()
    assert result.returncode == 2
    assert lines[-1].startswith("plots analyze: error: ") and "Traceback" not in result.stderr
    assert len(lines) == (2 if case == "all refused" else 1)  # the refused run is named first
    assert not (tmp_path / "out").exists()


# ---------------------------------------------------------------- the teaching figure


def test_rank_probabilities_and_weights_follow_the_formulas():
    n = 1000
    np.testing.assert_allclose(per_sampling.rank_probabilities(n, 0.0), np.full(n, 1 / n))
    p = per_sampling.rank_probabilities(n, 0.7)
    assert p.sum() == pytest.approx(1.0) and p[0] / p[9] == pytest.approx(10**0.7)
    weights = per_sampling.importance_weights(p, 0.5)
    ranks = np.arange(1, n + 1)
    np.testing.assert_allclose(weights, (ranks / n) ** (0.7 * 0.5))  # (k / N)^(αβ)


def test_the_stratified_bootstrap_is_scipys_with_each_task_a_sample():
    # scipy.stats.bootstrap, given every task of every sample as a sample of its own and the
    # percentile method, draws the same resamples from the same generator: the same interval
    # (to the rounding of its quantile, which it computes otherwise than numpy's percentile).
    rng = np.random.default_rng(5)
    per = [rng.normal(size=5), rng.normal(size=7), rng.normal(size=10)]
    uniform = [rng.normal(size=6), rng.normal(size=5), rng.normal(size=10)]
    for statistic, samples in [
        (pooled_iqm, [per]),
        (average_probability_of_improvement, [per, uniform]),
    ]:
        sizes = np.cumsum([len(tasks) for tasks in samples])[:-1]

        def regrouped(*tasks, axis, statistic=statistic, sizes=sizes):
            groups = np.split(np.arange(len(tasks)), sizes)
            return statistic(*([tasks[i] for i in g] for g in groups), axis=axis % tasks[0].ndim)

        ours = stratified_bootstrap_ci(statistic, *samples, reps=500, seed=3)
        flat = [task for tasks in samples for task in tasks]
        rng = np.random.default_rng(3)
        scipys = scipy.stats.bootstrap(
            flat, regrouped, n_resamples=500, axis=0, method="percentile", rng=rng
        ).confidence_interval
        assert ours[1] == pytest.approx(scipys.low, abs=1e-12)
        assert ours[2] == pytest.approx(scipys.high, abs=1e-12)


def test_the_committed_results_regenerate():
    # The regeneration command on three of the studies: every file it writes equals the
    # committed one, byte for byte, the "Made by" command of a table apart.
    command = [sys.executable, "-m", "plots", "all", "--check"]
    command += ["--only", "paper", "learning_check", "quick_example"]
    done = subprocess.run(command, capture_output=True, text=True, timeout=600, cwd=REPO)
    assert done.returncode == 0, done.stdout + done.stderr
    assert done.stdout.splitlines()[-1].endswith("; all equal")


@pytest.mark.parametrize(
    "command, line",
    [
        (["plots", "nope"], "plots: error: no command 'nope': one of analyze, anchor,"),
        (["plots", "analyze", "--reps"], "plots analyze: error: argument --reps: expected one"),
        (["sweep.equivalence", "no-such-commit"], "sweep.equivalence: error: no-such-commit is"),
    ],
)
def test_the_commands_speak_with_one_error_line(command, line):
    done = subprocess.run(
        [sys.executable, "-m", *command], capture_output=True, text=True, cwd=REPO, timeout=60
    )
    assert done.returncode == 2 and done.stdout == ""
    assert done.stderr.count("\n") == 1 and done.stderr.startswith(line), done.stderr
