"""Tests of plots/preset_power.py: the intervals are analyze.py's, a run cut at a budget is the run
that long, the seed sets, what counts as shown, the fractions on runs whose every number is
known, the committed table against the quick preset and against results.md, and bad input."""

import math
import pathlib

import numpy as np
import pytest
from test_analysis import REPO, make_run

from plots import analyze, measures, preset_power
from plots.run_folders import pool_runs
from sweep import sweep

IP = "InvertedPendulum-v5"  # threshold 900; make_run: evaluations every 1000 steps to 5000,
# episodes of 100 steps


def reaching_at(step):
    """Five evaluations that reach 900 first at `step` (never for None)."""
    return [1000.0 if step is not None and 1000 * (i + 1) >= step else 0.0 for i in range(5)]


def pools_of(root, uniform, per, script="ddpg_per_rank"):
    """{env: {script: runs}} of runs reaching the threshold at the given steps, seeds 1, 2, ..."""
    for seed, (u, p) in enumerate(zip(uniform, per), start=1):
        make_run(str(root), "ddpg_uniform", seed, reaching_at(u))
        make_run(str(root), script, seed, reaching_at(p))
    pools, refused = pool_runs([str(root)])
    assert refused == []
    return measures.in_order(pools)


def records(pools, steps=5000):
    return [preset_power.records(pools[IP][s], steps) for s in ("ddpg_uniform", "ddpg_per_rank")]


def test_the_episode_ratio_is_analyzes(tmp_path):
    pools = pools_of(tmp_path, [3000, 4000, 5000, 4000, 3000], [2000, 2000, 3000, 1000, 2000])
    uniform, per = records(pools)
    rows = [list(r.values()) for r in (per, uniform)]
    found = preset_power.interval("episodes", *rows, 2000, 0)
    # episodes by then: uniform 30 40 50 40 30 (IQM of the middle three: 36.7), PER 20 20 30 10 20
    assert found[0] == pytest.approx(20 / (110 / 3))
    assert analyze.episode_ratio_cell(*rows, 2000, 0) == measures.cell(found, digits=2)


def test_a_run_that_never_reached_the_threshold_gives_no_interval(tmp_path):
    pools = pools_of(tmp_path, [3000] * 5, [2000] * 4 + [None])
    uniform, per = records(pools)
    rows = [list(r.values()) for r in (per, uniform)]
    assert preset_power.interval("episodes", *rows, 500, 0) is None
    assert analyze.episode_ratio_cell(*rows, 500, 0).startswith("≥")  # a bound: not shown


def test_a_run_cut_at_a_budget_is_the_run_that_long(tmp_path):
    pools = pools_of(tmp_path, [4000] * 5, [2000] * 5)
    uniform, per = records(pools, steps=3000)
    assert [r["reached"] for r in uniform.values()] == [False] * 5  # 4000 is past the cut
    assert [r["episodes"] for r in uniform.values()] == [30.0] * 5  # all its episodes by 3000
    assert [r["episodes"] for r in per.values()] == [20.0] * 5
    # its last 3 evaluations up to 3000: 0, 1000, 1000 (uncut, the last 3 of 5 are all 1000)
    assert [r["final"] for r in per.values()] == pytest.approx([2000 / 3] * 5)
    run = preset_power.cut(pools[IP]["ddpg_uniform"][0], 3000)
    assert list(run.evals["global_step"]) == [1000, 2000, 3000]
    assert run.config["total_timesteps"] == 3000 and run.progress["global_step"][-1] == 3000


def test_the_seed_sets():
    rng = np.random.default_rng(0)
    subsets, drawn = preset_power.seed_sets([1, 2, 3, 4, 5, 6], 5, 40, rng)
    assert len(subsets) == math.comb(6, 5) == len(set(subsets))
    assert len(drawn) == 40 and all(len(d) == 5 and set(d) <= set(range(1, 7)) for d in drawn)
    assert any(len(set(d)) < 5 for d in drawn)  # drawn with replacement
    assert preset_power.seed_sets([1, 2, 3], 3, 1, rng)[0] == []  # all the seeds: no subset


@pytest.mark.parametrize(
    "found, null, side, expected",
    [
        ((0.8, 0.6, 0.9), 0.5, 1, True),
        ((0.8, 0.5, 0.9), 0.5, 1, False),  # touching no effect is not past it
        ((0.2, 0.1, 0.4), 0.5, 1, False),  # the other side
        ((0.2, 0.1, 0.4), 0.5, -1, True),
        ((0.8, 0.7, 0.9), 1.0, -1, True),
        ((1.0, np.nan, np.nan), 0.5, 1, False),  # one seed: no interval
        (None, 1.0, -1, False),
    ],
)
def test_what_counts_as_shown(found, null, side, expected):
    assert preset_power.shown(found, null, side) is expected


def test_the_fractions_where_every_seed_set_shows_it_and_where_none_does(tmp_path):
    # PER reaches the threshold at 1000 in every seed, uniform at 3000 to 5000: every set shows
    # the ratio below 1. No curve ever falls (every drop below best is 0): P(PER steadier) = 0.5
    # in every set, never shown.
    pools = pools_of(tmp_path, [3000, 4000, 5000, 3000, 4000, 5000], [1000] * 6)
    rows = preset_power.power_rows(pools, None, 30, 200, 0)
    found = {cells[3]: (cells, fractions) for cells, fractions in rows}
    cells, fractions = found["episodes to threshold, PER / uniform"]
    assert cells[:3] == [IP, "5,000", "PER, rank-based"] and cells[4].endswith("(shown)")
    assert fractions == {("subsets", 5): 1.0, ("draws", 5): 1.0, ("subsets", 6): None,
                         ("draws", 6): 1.0}  # fmt: skip
    cells, fractions = found["P(PER steadier), drop below best"]
    assert cells[4] == "6 seeds: 0.50 [0.50, 0.50]"
    assert set(fractions.values()) == {0.0, None}


COMMITTED = REPO / "results" / "preset_power" / "preset_power.md"


def committed_row(env_id, steps, variant, measure):
    """The cells of one row of the committed table, by its first four cells."""
    for line in COMMITTED.read_text().splitlines():
        cells = [cell.strip() for cell in line.strip("|").split("|")]
        if cells[:4] == [env_id, f"{steps:,}", variant, measure]:
            return cells
    raise AssertionError(f"no row {env_id}, {steps}, {variant}, {measure} in {COMMITTED}")


def test_the_quick_preset_shows_its_result_in_95_percent_of_draws_of_its_size():
    runs = sweep.preset_runs("quick")
    (env_id,), (steps,) = {r.env_id for r in runs}, {r.total_timesteps for r in runs}
    seeds = {r.seed for r in runs}
    assert {r.script for r in runs} == {"ddpg_uniform", "ddpg_per_rank"}
    assert len(runs) == 2 * len(seeds)
    cells = committed_row(env_id, steps, "PER, rank-based", "episodes to threshold, PER / uniform")
    heading = COMMITTED.read_text().split("\n| task |", 1)[1].splitlines()[0]
    columns = ["task"] + [c.strip() for c in heading.strip("|").split("|")]
    fraction = cells[columns.index(f"draws of {len(seeds)}")]
    assert float(fraction.rstrip("%")) >= 95
    help_text = sweep.PRESETS["quick"].help
    assert f"{env_id}, {len(seeds)} seeds of {steps:,} steps" in help_text


def test_the_committed_table_gives_results_mds_ratio():
    """At the runs' own budget the ratio of all seeds is the one results/paper/results.md prints."""
    results = (REPO / "results" / "paper" / "results.md").read_text()
    for variant in ("PER, rank-based", "PER, proportional"):
        printed = next(
            line for line in results.split("## The paper's measures", 1)[1].splitlines()
            if line.startswith(f"| {IP} | {variant} |")
        )  # fmt: skip
        ratio = printed.strip("|").split("|")[-1].strip()
        cells = committed_row(IP, 50_000, variant, "episodes to threshold, PER / uniform")
        assert cells[4] == f"10 seeds: {ratio} (shown)"


def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys):
    for argv, message in [
        ([str(tmp_path / "missing")], "no such folder"),
        ([str(tmp_path)], "no run folders"),
        ([str(tmp_path), "--draws", "0"], "--draws must be at least 1"),
    ]:
        with pytest.raises(SystemExit) as exit_info:
            preset_power.main([*argv, "--out", str(tmp_path / "out")])
        assert exit_info.value.code == 2
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1
    assert not pathlib.Path(tmp_path / "out").exists()
