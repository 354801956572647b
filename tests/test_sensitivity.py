"""Tests of plots/sensitivity.py on synthetic run folders whose every number is known: which runs
form a configuration and which configuration is the default point, the change from the default
and its interval, D, P(PER changes less than uniform) and the verdict, the seeds filter, the
figure, the same output from the same seed, and bad input."""

import itertools
import json
import os
import subprocess
import sys

import numpy as np
import pytest
from test_analysis import table_row, write_csv

from plots import cli, run_folders, sensitivity

IDP, HOPPER, CHEETAH = "InvertedDoublePendulum-v5", "Hopper-v5", "HalfCheetah-v5"
SCRIPTS = ["ddpg_uniform", "ddpg_per_proportional", "ddpg_per_rank"]
UNIFORM, PROPORTIONAL, RANK = SCRIPTS
L2 = "`--critic-l2 0`"
CLOCK = itertools.count(1000)  # the runs' unix times: every folder name its own


def write_run(root, script, seed, returns, env_id=IDP, total=5000, blob=None, **flags):
    """A finished run at the script's defaults but for `flags` (None: the key is not recorded,
    as by a version without the flag); `returns`: its five evaluations, or one value for all."""
    returns = [returns] * 5 if np.isscalar(returns) else returns
    unix_time = flags.pop("unix_time", next(CLOCK))
    path = os.path.join(root, f"{env_id}__{script}__{seed}__{unix_time}")
    os.makedirs(path)
    config = {**sensitivity.script_defaults(script), "eval_every": total // 5, **flags}
    config = {key: value for key, value in config.items() if value is not None}
    config.update(env_id=env_id, seed=seed, total_timesteps=total, threads=1, runs_dir=str(root))
    blob = blob or f"{script}-blob"
    config["provenance"] = {"git_commit": "c0", "script_blob": blob, "script_dirty": False}
    with open(os.path.join(path, "config.json"), "w") as f:
        json.dump(config, f)
    steps = [total // 5 * (i + 1) for i in range(5)]
    write_csv(os.path.join(path, "eval.csv"), {"global_step": steps, "eval_return_mean": returns})
    write_csv(os.path.join(path, "progress.csv"), {"global_step": steps, "sps": [100.0] * 5})
    return path


def write_cells(root, cells, env_id=IDP, total=5000):
    """{(script, flags as a tuple of pairs): [value per seed]}: constant curves, seeds 1, 2, ..."""
    for (script, flags), values in cells.items():
        for seed, value in enumerate(values, start=1):
            write_run(root, script, seed, value, env_id, total, **dict(flags))


NO_L2, LOW_TAU = (("critic_l2", 0.0),), (("tau", 0.001),)

# InvertedDoublePendulum-v5: uniform falls by 50 without L2, proportional by 5; rank-based is
# uniform's copy. The scale is the IQM of the nine default runs, 90 90 100 100 110 110 140 150 160:
# 100 100 110 110 140 are left, 112 their mean.
IDP_CELLS = {
    (UNIFORM, ()): [90, 100, 110],
    (UNIFORM, NO_L2): [40, 50, 60],
    (PROPORTIONAL, ()): [140, 150, 160],
    (PROPORTIONAL, NO_L2): [135, 145, 155],
    (RANK, ()): [90, 100, 110],
    (RANK, NO_L2): [40, 50, 60],
}
IDP_SCALE = 112
# Hopper-v5: every default at 1000 (the scale); with tau 0.001 uniform falls by 200,
# proportional by 100, rank-based (uniform's copy again) by 200.
HOPPER_CELLS = {
    (UNIFORM, ()): [990, 1000, 1010],
    (UNIFORM, LOW_TAU): [790, 800, 810],
    (PROPORTIONAL, ()): [990, 1000, 1010],
    (PROPORTIONAL, LOW_TAU): [890, 900, 910],
    (RANK, ()): [990, 1000, 1010],
    (RANK, LOW_TAU): [790, 800, 810],
}


@pytest.fixture
def study_runs(tmp_path):
    """The two tasks, the default points in one folder and the settings in another."""
    defaults, settings = tmp_path / "runs", tmp_path / "sensitivity"
    for cells, env_id in [(IDP_CELLS, IDP), (HOPPER_CELLS, HOPPER)]:
        write_cells(defaults, {k: v for k, v in cells.items() if not k[1]}, env_id)
        write_cells(settings, {k: v for k, v in cells.items() if k[1]}, env_id)
    return [str(defaults), str(settings)]


def study_of(folders, seeds=None):
    runs, refused = run_folders.usable_runs(folders, run_folders.read_equivalences({}))
    assert refused == []
    return sensitivity.build_study([run for run in runs if seeds is None or run.seed in seeds])


def run_main(folders, out, *flags, capsys=None):
    """sensitivity.main in this process: (sensitivity.md, stderr)."""
    sensitivity.main([*map(str, folders), "--out", str(out), "--reps", "300", *flags])
    return (out / "sensitivity.md").read_text(), capsys.readouterr().err if capsys else ""


# ---------------------------------------------------------------- configurations


def test_defaults_are_read_from_the_scripts_args():
    defaults = sensitivity.script_defaults(PROPORTIONAL)
    assert defaults["critic_l2"] == 0.01 and defaults["buffer_size"] == 10_000
    assert defaults["alpha"] == 0.6 and defaults["beta0"] == 0.4
    for left_out in ("seed", "env_id", "total_timesteps", "eval_every", "eval_episodes"):
        assert left_out not in defaults
    assert sensitivity.script_defaults("no_such_script") is None


def test_default_points_and_settings_are_found_across_folders(study_runs):
    study = study_of(study_runs)
    assert study.left_out == [] and list(study.tasks) == [(HOPPER, 5000), (IDP, 5000)]
    by_script = study.tasks[IDP, 5000]
    assert list(by_script) == SCRIPTS
    assert all(list(c) == ["default", "--critic-l2 0"] for c in by_script.values())
    assert [run.seed for run in by_script[UNIFORM]["--critic-l2 0"].runs] == [1, 2, 3]


def test_a_configuration_that_differs_in_two_flags_is_left_out(tmp_path, capsys):
    root = tmp_path / "runs"
    write_cells(root, {k: v for k, v in IDP_CELLS.items()})
    for seed in (1, 2):
        write_run(root, UNIFORM, seed, 5.0, tau=0.001, buffer_size=100_000, unix_time=2000 + seed)
    study = study_of([str(root)])
    why = "differs from the defaults in 2 flags: --buffer-size 100000, --tau 0.001"
    assert [(t, s, setting, why_) for t, s, setting, _, why_ in study.left_out] == [
        ((IDP, 5000), UNIFORM, None, why)
    ]
    markdown, err = run_main([root], tmp_path / "out", capsys=capsys)
    assert f"- {IDP}, 5,000 steps, uniform (seeds 1, 2): {why}." in markdown
    assert f"leave out {IDP}, 5,000 steps, uniform: {why}" in err.splitlines()


def test_eval_every_is_not_a_setting(tmp_path):
    root = tmp_path / "runs"
    write_cells(root, {k: v for k, v in IDP_CELLS.items() if not k[1]})
    for seed in (1, 2, 3):
        write_run(root, UNIFORM, seed, 50.0, critic_l2=0.0, eval_every=500)
    assert list(study_of([str(root)]).tasks[IDP, 5000][UNIFORM]) == ["default", "--critic-l2 0"]


def test_a_flag_the_runs_do_not_record_counts_as_its_default_and_is_named(tmp_path, capsys):
    root = tmp_path / "runs"
    write_cells(root, {k: v for k, v in IDP_CELLS.items() if k[0] != UNIFORM})
    for seed, value in enumerate(IDP_CELLS[UNIFORM, ()], start=1):
        write_run(root, UNIFORM, seed, value, hidden_1=None)
    configuration = study_of([str(root)]).tasks[IDP, 5000][UNIFORM]["default"]
    assert configuration.unrecorded == ["hidden_1"]
    markdown, _ = run_main([root], tmp_path / "out", capsys=capsys)
    assert f"| {IDP}, 5,000 steps | uniform | default | 1, 2, 3 | ddpg_uniform | hidden_1 |" in (
        markdown
    )


def test_a_script_without_a_default_point_gets_no_numbers(tmp_path, capsys):
    root = tmp_path / "runs"
    write_cells(root, {k: v for k, v in IDP_CELLS.items() if k != (RANK, ())})
    study = study_of([str(root)])
    assert list(study.tasks[IDP, 5000]) == [UNIFORM, PROPORTIONAL]
    why = "no default point of this script on this task"
    assert [(s, setting, w) for _, s, setting, _, w in study.left_out] == [
        (RANK, "--critic-l2 0", why)
    ]
    markdown, _ = run_main([root], tmp_path / "out", capsys=capsys)
    assert f"PER, rank-based has no default point here: no numbers for {L2}." in markdown
    assert "| default | PER, rank-based |" not in markdown


def test_runs_of_one_configuration_pool_only_with_the_same_code(tmp_path):
    root = tmp_path / "runs"
    write_cells(root, IDP_CELLS)
    other = write_run(root, UNIFORM, 4, 0.0, critic_l2=0.0, blob="other-blob")
    study = study_of([str(root)])
    assert [run.seed for run in study.tasks[IDP, 5000][UNIFORM]["--critic-l2 0"].runs] == [1, 2, 3]
    ((path, reason),) = study.refused
    assert path == other and "ddpg_uniform.py other-blob differs from ddpg_uniform-blob" in reason


def test_a_setting_that_ran_other_code_than_its_default_point_is_flagged(tmp_path, capsys):
    root = tmp_path / "runs"
    write_cells(root, {k: v for k, v in IDP_CELLS.items() if k != (UNIFORM, NO_L2)})
    for seed, value in enumerate(IDP_CELLS[UNIFORM, NO_L2], start=1):
        write_run(root, UNIFORM, seed, value, critic_l2=0.0, blob="new-blob")
    markdown, err = run_main([root], tmp_path / "out", capsys=capsys)
    line = (
        f"{IDP}, 5,000 steps, uniform, {L2}: ddpg_uniform.py new-blob where the default point "
        "ran ddpg_uniform-blob"
    )
    assert f"**Other code than the default point.** {line}." in markdown
    assert f"warning: other code than the default point: {line}" in err.splitlines()


# ---------------------------------------------------------------- the numbers


def test_the_change_from_the_default_and_its_interval_by_hand(tmp_path, capsys):
    root = tmp_path / "runs"
    write_cells(root, {(UNIFORM, ()): [100, 100, 100], (UNIFORM, NO_L2): [0, 10]})
    markdown, _ = run_main([root], tmp_path / "out", capsys=capsys)
    # Resampling [0, 10] gives a mean of 0, 5 or 10 with chances 1/4, 1/2, 1/4: the 2.5% and
    # 97.5% quantiles are 0 and 10. The default's three seeds are all 100, so the change from
    # it is the setting's IQM minus 100 in every resample.
    row = table_row(markdown, f"### {IDP}", L2)
    assert row[1:] == ["uniform", "2"] + ["5 [0, 10]", "-95 [-100, -90]"] * 2 + ["0/2"]
    assert table_row(markdown, f"### {IDP}", "default")[3:5] == ["100 [100, 100]", "-"]


def test_the_reached_column_counts_runs_at_the_threshold_by_the_end(tmp_path, capsys):
    root = tmp_path / "runs"
    write_run(root, UNIFORM, 1, [0, 9000, 100, 100, 100])  # reached it, then fell
    write_run(root, UNIFORM, 2, 8999.0)
    write_run(root, UNIFORM, 1, [0, 0, 0, 0, 9000], critic_l2=0.0)  # at the last evaluation
    markdown, _ = run_main([root], tmp_path / "out", capsys=capsys)
    assert table_row(markdown, f"### {IDP}", "default")[-1] == "1/2"
    assert table_row(markdown, f"### {IDP}", L2)[-1] == "1/1"


def test_a_task_without_a_threshold_has_no_reached_column(tmp_path, capsys):
    root = tmp_path / "runs"
    for seed in (1, 2):
        write_run(root, UNIFORM, seed, 100.0, env_id="Pendulum-v1")
        write_run(root, UNIFORM, seed, 50.0, env_id="Pendulum-v1", critic_l2=0.0)
    markdown, _ = run_main([root], tmp_path / "out", capsys=capsys)
    row = table_row(markdown, "### Pendulum-v1", L2)
    assert row[1:] == ["uniform", "2"] + ["50 [50, 50]", "-50 [-50, -50]"] * 2


def d_result(folders, per, metric="final", tasks=None):
    study = study_of(folders)
    chosen = {t: study.tasks[t] for t in tasks or study.tasks}
    pairs, _ = sensitivity.pairs_for(chosen, per, metric, 300, 0)
    return sensitivity.d_estimate(chosen, pairs, per, metric, 1000, 0), pairs


@pytest.mark.parametrize("metric", ["final", "auc"])
def test_d_by_hand_where_per_changes_less(study_runs, metric):
    result, pairs = d_result(study_runs, PROPORTIONAL, metric, tasks=[(IDP, 5000)])
    assert pairs == [((IDP, 5000), "--critic-l2 0")]
    assert result["scale"] == {(IDP, 5000): pytest.approx(IDP_SCALE)}
    # |Δ_uniform| = 50 / 112, |Δ_proportional| = |145 - 150| / 112
    assert result["s_uniform"][0] == pytest.approx(50 / IDP_SCALE)
    assert result["s_per"][0] == pytest.approx(5 / IDP_SCALE)
    assert result["d"][0] == pytest.approx(45 / IDP_SCALE)
    # In every resample uniform moves by 30 or more, proportional by 25 or less.
    assert result["d"][1] > 0 and result["p"] == 1.0 and result["fewer"] == 1
    assert sensitivity.verdict(*result["d"][1:]) == "supported"


def test_d_over_all_tasks_averages_the_pairs_each_in_its_own_tasks_units(study_runs):
    result, pairs = d_result(study_runs, PROPORTIONAL)
    assert len(pairs) == 2
    assert result["scale"] == {(IDP, 5000): pytest.approx(IDP_SCALE), (HOPPER, 5000): 1000.0}
    assert result["d"][0] == pytest.approx((45 / IDP_SCALE + 100 / 1000) / 2)
    assert result["d"][1] > 0 and result["fewer"] == 2


def test_d_where_per_changes_as_uniform_does(study_runs):
    # Rank-based is uniform's copy, seed for seed. The runs of one seed move together in the
    # resamples, so the copy moves as uniform does in every one: D is 0 in each.
    result, _ = d_result(study_runs, RANK)
    assert result["d"] == (0.0, 0.0, 0.0) and result["harm"] == (0.0, 0.0, 0.0)
    assert result["fewer"] == 0 and result["p"] == 0.5 == result["p_harm"]
    assert sensitivity.verdict(*result["d"][1:]) == "not shown"


def test_cells_that_ran_other_seeds_are_resampled_on_their_own(tmp_path):
    # As above, but rank-based's setting lacks seed 3: its two runs draw apart from uniform's
    # three, so D moves in the resamples.
    root = tmp_path / "runs"
    cells = {key: values for key, values in IDP_CELLS.items() if key[0] != PROPORTIONAL}
    cells[RANK, NO_L2] = [40, 50]
    write_cells(root, cells)
    result, _ = d_result([str(root)], RANK)
    assert result["d"][1] < result["d"][2]


def test_the_seeds_of_two_tasks_are_drawn_apart(tmp_path):
    # Every default at 100. Without L2 uniform's two seeds give 0 and 200 on
    # InvertedDoublePendulum-v5, proportional's 200 and 0 on Hopper-v5; the rest stay at 100. Were
    # the two tasks' seeds drawn together, uniform's move on one task would match proportional's
    # on the other in every resample and D would be 0 in each; drawn apart, D moves.
    root = tmp_path / "runs"
    steady = {(s, flags): [100, 100] for s in (UNIFORM, PROPORTIONAL) for flags in ((), NO_L2)}
    write_cells(root, steady | {(UNIFORM, NO_L2): [0, 200]}, IDP)
    write_cells(root, steady | {(PROPORTIONAL, NO_L2): [200, 0]}, HOPPER)
    result, _ = d_result([str(root)], PROPORTIONAL)
    assert result["d"][0] == 0.0 and result["d"][1] < 0 < result["d"][2]


# InvertedDoublePendulum-v5, every run of a cell alike, every default at 100 (the scale): with
# tau 0.001 uniform gains 100 and proportional drops 10; without L2 uniform drops 50 and
# proportional 20. Per pair, |Δ_uniform| - |Δ_PER| is 0.9 and 0.3, the drops' difference
# 0 - 0.1 and 0.5 - 0.2.
GAIN_CELLS = {
    (UNIFORM, ()): [100, 100],
    (UNIFORM, LOW_TAU): [200, 200],
    (UNIFORM, NO_L2): [50, 50],
    (PROPORTIONAL, ()): [100, 100],
    (PROPORTIONAL, LOW_TAU): [90, 90],
    (PROPORTIONAL, NO_L2): [80, 80],
}
TAU = "`--tau 0.001`"


def test_the_harm_only_d_counts_a_gain_as_nothing(tmp_path):
    root = tmp_path / "runs"
    write_cells(root, GAIN_CELLS)
    result, pairs = d_result([str(root)], PROPORTIONAL)
    assert result["d"] == pytest.approx((0.6, 0.6, 0.6))  # (0.9 + 0.3) / 2
    assert result["h_uniform"] == pytest.approx((0.25, 0.25, 0.25))  # (0 + 0.5) / 2
    assert result["h_per"] == pytest.approx((0.15, 0.15, 0.15))  # (0.1 + 0.2) / 2
    assert result["harm"] == pytest.approx((0.1, 0.1, 0.1))
    assert result["p"] == 1.0 == result["p_harm"]
    # each pair left out in turn: the other pair's numbers
    tau, l2 = pairs
    assert result["d_without"][tau] == pytest.approx((0.3, 0.3, 0.3))
    assert result["d_without"][l2] == pytest.approx((0.9, 0.9, 0.9))
    assert result["harm_without"][tau] == pytest.approx((0.3, 0.3, 0.3))
    assert result["harm_without"][l2] == pytest.approx((-0.1, -0.1, -0.1))


def test_a_gain_of_per_counts_as_nothing_in_its_drops(tmp_path):
    # With batch 64 uniform drops 10 and proportional gains 30: D = 0.1 - 0.3, the drops' 0.1 - 0.
    root = tmp_path / "runs"
    cells = {key: v for key, v in GAIN_CELLS.items() if not key[1]}
    cells |= {
        (UNIFORM, (("batch_size", 64),)): [90, 90],
        (PROPORTIONAL, (("batch_size", 64),)): [130, 130],
    }
    write_cells(root, cells)
    result, _ = d_result([str(root)], PROPORTIONAL)
    assert result["d"] == pytest.approx((-0.2, -0.2, -0.2))
    assert result["h_per"] == (0.0, 0.0, 0.0) and result["harm"] == pytest.approx((0.1, 0.1, 0.1))


def test_one_pair_alone_has_no_leave_one_out(tmp_path):
    root = tmp_path / "runs"
    write_cells(root, {key: v for key, v in GAIN_CELLS.items() if key[1] != NO_L2})
    result, _ = d_result([str(root)], PROPORTIONAL)
    assert result["harm"] == pytest.approx((-0.1, -0.1, -0.1)) and result["p_harm"] == 0.0
    assert result["d_without"] == {} == result["harm_without"]


def test_the_markdown_and_the_caption_show_the_harm_only_d_and_the_pairs_left_out(tmp_path, capsys):
    root = tmp_path / "runs"
    write_cells(root, GAIN_CELLS)
    markdown, _ = run_main([root], tmp_path / "out", capsys=capsys)
    final = markdown.split("### Final return", 1)[1].split("### AUC")[0]
    harm = final.split("Counting only the drops below the default:", 1)[1]
    row = table_row(harm, "| PER variant | task | settings | H uniform", "PER, proportional")
    assert row[2:] == ["2", "0.250 [0.250, 0.250]", "0.150 [0.150, 0.150]",
                       "0.100 [0.100, 0.100]", "1.000"]  # fmt: skip
    left = final.split("With each pair left out in turn", 1)[1]
    assert [line for line in left.splitlines() if line.startswith("| PER, proportional |")] == [
        f"| PER, proportional | {IDP}, 5,000 steps, {TAU} | 0.300 [0.300, 0.300] "
        "| 0.300 [0.300, 0.300] |",
        f"| PER, proportional | {IDP}, 5,000 steps, {L2} | 0.900 [0.900, 0.900] "
        "| -0.100 [-0.100, -0.100] |",
    ]
    verdicts = markdown.split("## Claim 6", 1)[1]
    assert (
        "- PER, proportional: final return **supported**, D = 0.600 [0.600, 0.600], harm-only "
        "D = 0.100 [0.100, 0.100] (**supported**); with one pair left out D is 0.300 to 0.900, "
        "2 intervals clear of 0;" in verdicts
    )
    study = study_of([str(root)])
    note = sensitivity.caption([o for _, o, _ in sensitivity.d_tables(study, 300, 0)])
    assert note.splitlines()[0] == (
        "PER, proportional: D = 0.600 [0.600, 0.600] (supported), harm-only D = 0.100 "
        "[0.100, 0.100] (supported); with one pair left out D is 0.300 to 0.900, 2 intervals "
        "clear of 0"
    )


def test_the_scale_is_recomputed_in_every_resample(tmp_path):
    # Uniform falls by 50, proportional by 10, in every resample: their seeds agree. The scale
    # pools rank-based's default runs, 0 and 400, with the four at 100: its IQM is 100, and in a
    # resample 75 (rank-based drew 0 twice, chance 1/4), 100 (1/2) or 175 (400 twice, 1/4).
    root = tmp_path / "runs"
    cells = {(UNIFORM, ()): [100, 100], (UNIFORM, NO_L2): [50, 50], (RANK, ()): [0, 400]}
    cells |= {(PROPORTIONAL, ()): [100, 100], (PROPORTIONAL, NO_L2): [90, 90]}
    write_cells(root, cells)
    result, _ = d_result([str(root)], PROPORTIONAL)
    assert result["d"] == pytest.approx((40 / 100, 40 / 175, 40 / 75))


def test_a_tie_in_every_resample_counts_one_half(tmp_path):
    root = tmp_path / "runs"
    constant = {(s, flags): [100, 100] for s in (UNIFORM, RANK) for flags in ((), NO_L2)}
    write_cells(root, constant)
    result, _ = d_result([str(root)], RANK)
    assert result["d"] == (0.0, 0.0, 0.0) and result["p"] == 0.5


@pytest.mark.parametrize(
    "low, high, expected",
    [
        (0.01, 0.2, "supported"),
        (0.0, 0.2, "not shown"),  # touching 0 is not above it
        (-0.05, 0.2, "not shown"),
        (-0.2, 0.0, "not shown"),
        (-0.2, -0.01, "contradicted"),
    ],
)
def test_the_verdict_rule(low, high, expected):
    assert sensitivity.verdict(low, high) == expected


def test_a_task_whose_scale_is_not_above_0_stays_out_of_d(tmp_path):
    root = tmp_path / "runs"
    cells = {(s, flags): [-500, -500] for s in (UNIFORM, PROPORTIONAL) for flags in ((), NO_L2)}
    write_cells(root, cells, CHEETAH, 300_000)
    study = study_of([str(root)])
    pairs, left = sensitivity.pairs_for(study.tasks, PROPORTIONAL, "final", 300, 0)
    assert pairs == []
    assert left == [
        ((CHEETAH, 300_000), "--critic-l2 0", "the task's scale, -500 [-500, -500], is not above 0")
    ]


def test_the_markdown_shows_d_p_and_the_verdicts(study_runs, tmp_path, capsys):
    markdown, _ = run_main(study_runs, tmp_path / "out", capsys=capsys)
    final = markdown.split("### Final return", 1)[1].split("### AUC")[0]
    row = table_row(final, "| PER variant", "PER, proportional | all tasks")
    assert row[2:4] == ["2", "-"]
    assert row[6].startswith(f"{(45 / IDP_SCALE + 0.1) / 2:.3f} [")
    assert row[7:] == ["1.000", "2 of 2"]
    idp = table_row(final, "| PER variant", f"PER, proportional | {IDP}, 5,000 steps")
    assert idp[2:4] == ["1", "112"]
    verdicts = markdown.split("## Claim 6", 1)[1]
    assert "- PER, proportional: final return **supported**, D = " in verdicts
    assert "; AUC **supported**, D = " in verdicts
    assert "- PER, rank-based: final return **not shown**, D = 0.000 [" in verdicts
    assert "its low end > 0" in verdicts and "its high end < 0" in verdicts


# ---------------------------------------------------------------- the command


def test_the_seeds_filter(study_runs, tmp_path, capsys):
    markdown, _ = run_main(study_runs, tmp_path / "out", "--seeds", "1", "3", capsys=capsys)
    assert table_row(markdown, f"### {IDP}", L2)[1:3] == ["uniform", "2"]
    assert "12 usable runs of other seeds or tasks (--seeds, --env-ids) not used." in markdown
    study = study_of(study_runs, seeds={1, 3})
    assert [r.seed for r in study.tasks[IDP, 5000][UNIFORM]["default"].runs] == [1, 3]
    assert cli.parse_seeds(["1-3", "7"]) == [1, 2, 3, 7]


def test_stage_2_default_points_from_the_reproduction_and_one_setting(tmp_path, capsys):
    # HalfCheetah-v5 at the defaults fails (-500 every seed); without L2 uniform learns in two
    # seeds of three, proportional in all three (above every uniform run), rank-based in none.
    runs, no_l2 = tmp_path / "runs", tmp_path / "no_l2"
    setting = {UNIFORM: [3500, 3600, 100], PROPORTIONAL: [4000] * 3, RANK: [100] * 3}
    for script in SCRIPTS:
        for seed in (1, 2, 3):
            write_run(runs, script, seed, -500.0, CHEETAH, 300_000)
            write_run(runs, script, seed, 100.0, IDP)
            value = setting[script][seed - 1]
            write_run(no_l2, script, seed, value, CHEETAH, 300_000, critic_l2=0.0)
    markdown, _ = run_main([runs, no_l2], tmp_path / "out", capsys=capsys)
    cheetah = markdown.split(f"### {CHEETAH}, 300,000 steps: threshold 3,000", 1)[1]
    # A resample of three seeds is all 100 (or all 3600) with chance 1/27, above 2.5%.
    cells = ["2,400 [100, 3,600]", "2,900 [600, 4,100]"] * 2
    assert table_row(cheetah, "| setting", L2)[1:] == ["uniform", "3", *cells, "2/3"]
    assert table_row(cheetah, "| setting", "default")[-1] == "0/3"
    improvement = cheetah.split("P(PER > uniform) at each setting:", 1)[1]
    assert table_row(improvement, "| setting", "default")[2:] == ["0.50 [0.50, 0.50]"] * 2
    row = table_row(improvement, "| setting", L2)
    assert row[1:] == ["PER, proportional"] + ["1.00 [1.00, 1.00]"] * 2
    # Its scale, the IQM of the default runs, is -500: HalfCheetah-v5 stays out of D.
    assert "`--critic-l2 0`: the task's scale, -500 [-500, -500], is not above 0." in markdown
    # InvertedDoublePendulum-v5 has its default point only: named among the runs, in no table.
    assert f"### {IDP}" not in markdown
    tail = "Tasks with their default point only (no setting changed), not used:\n\n"
    assert f"{tail}- {IDP}, 5,000 steps: 9 runs.\n" in markdown
    only, _ = run_main([runs, no_l2], tmp_path / "only", "--env-ids", CHEETAH, capsys=capsys)
    assert f"{IDP}" not in only and f"### {CHEETAH}" in only
    study = study_of([str(runs), str(no_l2)])
    assert list(study.tasks) == [(CHEETAH, 300_000)]
    assert [run.seed for run in study.default_only[IDP, 5000]] == [1, 2, 3] * 3


def test_the_command_writes_the_table_and_the_figure_and_repeats_itself(study_runs, tmp_path):
    out = tmp_path / "out"
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    command = [sys.executable, "-m", "plots", "sensitivity", *study_runs, "--out", str(out)]
    command += ["--reps", "200"]
    outputs = []
    for _ in range(2):
        done = subprocess.run(command, capture_output=True, text=True, env=env)
        assert done.returncode == 0 and done.stderr == "", done.stderr
        table, figure = out / "sensitivity.md", out / "sensitivity.png"
        assert done.stdout.split() == ["wrote", str(table), "wrote", str(figure)]
        outputs.append((table.read_bytes(), figure.read_bytes()))
    assert outputs[0] == outputs[1] and len(outputs[0][1]) > 10_000
    first = outputs[0][0].decode().splitlines()[2]
    assert first.startswith(f"Made by `python -m plots sensitivity {study_runs[0]} ")


@pytest.mark.parametrize(
    "flags, message",
    [
        (["missing-folder"], "no such folder: missing-folder"),
        (["EMPTY"], "no run folders"),
        (["RUNS", "--seeds", "1-"], "--seeds: '1-' is neither a seed nor a range like 1-10"),
        (["RUNS", "--seeds", "1", "5-1"], "--seeds: '5-1'"),
        (["RUNS", "--seeds", "1,3"], "--seeds: '1,3'"),
        (["RUNS", "--seeds", "one"], "--seeds: 'one'"),
        (["RUNS", "--seeds", "9"], "no usable run of the chosen --seeds and --env-ids"),
        (["RUNS", "--env-ids", "Walker2d-v5"], "--env-ids Walker2d-v5: no usable runs"),
        (["RUNS", "--reps", "0"], "--reps must be at least 1"),
        (["RUNS", "--out", "FILE"], "is a file, not a folder"),
        (["RUNS"], "no setting changed from a default point: every run is at the scripts'"),
    ],
)
def test_bad_input_is_one_line_exit_2_and_nothing_written(tmp_path, capsys, flags, message):
    runs, empty, file = tmp_path / "runs", tmp_path / "empty", tmp_path / "file"
    write_cells(runs, {k: v for k, v in IDP_CELLS.items() if not k[1]})
    empty.mkdir()
    file.write_text("")
    names = {"RUNS": str(runs), "EMPTY": str(empty), "FILE": str(file)}
    argv = [names.get(flag, flag) for flag in flags]
    if "--out" not in argv:
        argv += ["--out", str(tmp_path / "out")]
    with pytest.raises(SystemExit) as exit:
        sensitivity.main(argv)
    assert exit.value.code == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert ": error: " in line and message in line
    assert not (tmp_path / "out").exists() and file.read_text() == ""


def test_an_unreadable_equivalence_file_is_bad_input(tmp_path, capsys, monkeypatch):
    runs = tmp_path / "runs"
    write_cells(runs, {k: v for k, v in IDP_CELLS.items() if not k[1]})
    bad = tmp_path / "equivalent_versions.json"
    bad.write_text("{not json")
    monkeypatch.setattr(cli, "EQUIVALENCES", bad)
    with pytest.raises(SystemExit) as exit:
        sensitivity.main([str(runs), "--out", str(tmp_path / "out")])
    assert exit.value.code == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert "unreadable (JSONDecodeError" in line and not (tmp_path / "out").exists()
