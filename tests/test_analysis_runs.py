"""Tests of plots/run_folders.py and of the command on faulty and unusual run folders: cells that
are not numbers, half-written rows, runs shorter than an episode, equivalent versions of the
scripts, runs without provenance (a user's own), and the committed runs' provenance."""

import csv
import json
import os
import pathlib

import pytest
from test_analysis import (
    ENV,
    PROPORTIONAL,
    RANK,
    UNIFORM,
    analyze_command,
    make_run,
    refusals,
    table_row,
    write_csv,
)

from plots import analyze, cli, measures, run_folders

REPO = pathlib.Path(__file__).resolve().parent.parent


def edit_csv(path, line, column, text):
    """Set one cell of a CSV file (line 1 is the header)."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    rows[line - 1][rows[0].index(column)] = text
    with open(path, "w", newline="") as f:
        csv.writer(f).writerows(rows)


def edit_config(run, **changes):
    """Change keys of a run's config.json (None deletes one)."""
    path = os.path.join(run, "config.json")
    with open(path) as f:
        config = json.load(f)
    config.update(changes)
    config = {key: value for key, value in config.items() if value is not None}
    with open(path, "w") as f:
        json.dump(config, f)


def per_beats_uniform(root):
    """Three seeds of uniform, each beaten by each of three seeds of PER, proportional."""
    for seed in (1, 2, 3):
        make_run(root, "ddpg_uniform", seed, UNIFORM[seed])
        make_run(root, "ddpg_per_proportional", seed, PROPORTIONAL)


# ---------------------------------------------------------------- cells that are not numbers


@pytest.mark.parametrize(
    "file, line, column, text, message",
    [
        ("eval.csv", 4, "eval_return_mean", "", "empty"),
        ("eval.csv", 2, "global_step", "nan", "'nan'"),
        ("eval.csv", 6, "eval_return_mean", "inf", "'inf'"),
        ("progress.csv", 3, "sps", "", "empty"),
        ("progress.csv", 5, "replay_abs_td", "fast", "'fast'"),
        ("replay_counts.csv", 2, "transitions", "-inf", "'-inf'"),
    ],
)
def test_a_run_with_a_cell_that_is_not_a_finite_number_is_refused(
    tmp_path, file, line, column, text, message
):
    root = str(tmp_path)
    per_beats_uniform(root)
    run = make_run(root, "ddpg_per_proportional", 4, PROPORTIONAL)
    edit_csv(os.path.join(run, file), line, column, text)
    reason = f"{file} line {line}, column {column}: {message} where a finite number belongs"
    assert refusals(root) == {os.path.basename(run): reason}
    # The run is out of the numbers: PER's 3 runs beat uniform's on the AUC in every pair.
    pools, refused = run_folders.pool_runs([root])
    markdown = analyze.results_markdown(measures.in_order(pools), refused, "cmd", 100, 0)
    assert table_row(markdown, "## Probability", ENV)[2:5] == ["3, 3"] + ["1.00 [1.00, 1.00]"] * 2
    assert f"- `{os.path.basename(run)}`: {reason}" in markdown


def test_empty_diagnostics_before_the_first_update_are_allowed(tmp_path):
    # make_run leaves replay_age, replay_abs_td and ess empty on the first row, as the scripts do
    run = make_run(str(tmp_path), "ddpg_per_rank", 1, RANK)
    loaded = run_folders.load_run(run)
    assert run_folders.refusal(loaded) is None
    assert loaded.progress["ess"][1] == 20.0


# ---------------------------------------------------------------- truncated runs


def test_a_half_written_last_row_is_refused(tmp_path):
    root = str(tmp_path)
    per_beats_uniform(root)
    run = make_run(root, "ddpg_per_proportional", 4, PROPORTIONAL)
    columns = ["global_step", "eval_return_mean", "eval_return_std"]
    rows = [[1000 * i, 1000.0, 1.0] for i in range(1, 5)]
    with open(os.path.join(run, "eval.csv"), "w", newline="") as f:
        csv.writer(f).writerows([columns, *rows])
        f.write("5000,10\n")  # a run stopped while it wrote its last evaluation, at 5000 of 5000
    assert refusals(root) == {
        os.path.basename(run): "eval.csv line 6: 2 fields where the header has 3 "
        "(a half-written row)"
    }


def test_a_run_shorter_than_one_episode_is_refused(tmp_path):
    root = str(tmp_path)
    per_beats_uniform(root)
    run = make_run(root, "ddpg_per_proportional", 4, PROPORTIONAL)
    write_csv(os.path.join(run, "progress.csv"), {"global_step": [], "sps": []})  # header only
    reason = "progress.csv has no rows: the run ended before its first episode"
    assert refusals(root) == {os.path.basename(run): reason}
    result = analyze_command(root, "--out", str(tmp_path / "out"))
    assert result.returncode == 0 and result.stderr.splitlines() == [f"skip {run}: {reason}"]


@pytest.mark.parametrize("total", ["5000", 5000.0, True, [5000]])
def test_a_total_timesteps_that_is_not_a_whole_number_is_refused(tmp_path, total):
    root = str(tmp_path)
    per_beats_uniform(root)
    run = make_run(root, "ddpg_per_proportional", 4, PROPORTIONAL)
    edit_config(run, total_timesteps=total)
    reason = f"config.json total_timesteps is {total!r}, not a whole number"
    assert refusals(root) == {os.path.basename(run): reason}
    if isinstance(total, str):
        result = analyze_command(root, "--out", str(tmp_path / "out"))
        assert result.returncode == 0 and result.stderr.splitlines() == [f"skip {run}: {reason}"]


def test_config_and_provenance_that_are_not_objects_are_refused(tmp_path):
    root = str(tmp_path)
    listed = make_run(root, "ddpg_uniform", 1, [1.0] * 5)
    with open(os.path.join(listed, "config.json"), "w") as f:
        json.dump([1, 2], f)
    odd = make_run(root, "ddpg_uniform", 2, [1.0] * 5)
    edit_config(odd, provenance="abc")
    assert refusals(root) == {
        os.path.basename(listed): "config.json does not hold a JSON object",
        os.path.basename(odd): "config.json's provenance is not a JSON object",
    }


# ---------------------------------------------------------------- equivalent versions

OLD, NEW, NEWER, TREE = "old-rank-blob", "new-rank-blob", "newer-rank-blob", "tree-blob"


def equivalence_file(*entries, legacy=TREE):
    """The content of an equivalence file: legacy runs imported sumtree.py at `legacy`."""
    return {
        "about": "test",
        "legacy_files": {"sumtree.py": legacy, "checked": "test"},
        "equivalent": [
            {"file": name, "blob": blob, "same_as": old, "added_flags": flags, "checked": "t"}
            for name, blob, old, flags in entries
        ],
    }


NEW_IS_OLD = ("ddpg_per_rank.py", NEW, OLD, {"random_steps": 0})


def new_run(root, seed, blob=NEW, tree=TREE, **flags):
    """A rank-based run whose provenance records the files it imported (a newer sweep runner)."""
    run = make_run(root, "ddpg_per_rank", seed, RANK, random_steps=0, **flags)
    files = {"ddpg_per_rank.py": blob, "sumtree.py": tree}
    provenance = {"git_commit": "c1", "script_blob": blob, "script_dirty": False}
    edit_config(run, provenance=provenance | {"files": files, "dirty": []})
    return run


def old_runs(root, seeds=(1, 2)):
    """Rank-based runs whose provenance names only the script (as the committed runs' do)."""
    return [make_run(root, "ddpg_per_rank", seed, RANK, blob=OLD) for seed in seeds]


def test_runs_of_versions_recorded_as_equivalent_are_pooled(tmp_path):
    root = str(tmp_path)
    old_runs(root)
    new_run(root, 3)
    equivalences = run_folders.read_equivalences(equivalence_file(NEW_IS_OLD))
    pools, refused = run_folders.pool_runs([root], equivalences)
    assert refused == []
    runs = pools[ENV]["ddpg_per_rank"]
    assert [run.seed for run in runs] == [1, 2, 3]
    # The old runs count as run with random_steps 0, the flag the new version added.
    assert all(run.flags["random_steps"] == 0 for run in runs)
    assert {json.dumps(run.files, sort_keys=True) for run in runs} == {
        json.dumps({"ddpg_per_rank.py": OLD, "sumtree.py": TREE}, sort_keys=True)
    }
    markdown = analyze.results_markdown(measures.in_order(pools), refused, "cmd", 100, 0)
    assert f"| {ENV} | PER, rank-based | 1, 2, 3 | {NEW[:12]}, {OLD[:12]} |" in markdown


def test_a_chain_of_equivalences_is_followed(tmp_path):
    root = str(tmp_path)
    old_runs(root)
    new_run(root, 3)
    new_run(root, 4, blob=NEWER)
    newer = ("ddpg_per_rank.py", NEWER, NEW, {})
    equivalences = run_folders.read_equivalences(equivalence_file(NEW_IS_OLD, newer))
    pools, refused = run_folders.pool_runs([root], equivalences)
    assert refused == [] and [run.seed for run in pools[ENV]["ddpg_per_rank"]] == [1, 2, 3, 4]


def test_versions_not_recorded_as_equivalent_are_never_pooled(tmp_path):
    root = str(tmp_path)
    old_runs(root, seeds=(1, 2, 3))
    unrecorded = new_run(root, 4)
    other_tree = new_run(root, 5, blob=OLD, tree="tree-2")
    # No equivalence file: the new script is another program, and the old runs' sumtree.py is
    # not known, so no run of the new provenance joins them.
    refused = refusals(root)
    assert refused[os.path.basename(unrecorded)] == (
        f"ddpg_per_rank.py {NEW} differs from {OLD}; sumtree.py {TREE} differs from unrecorded "
        "(not recorded as equivalent) (kept: 3 runs)"
    )
    assert set(refused) == {os.path.basename(unrecorded), os.path.basename(other_tree)}
    # With it, the new script joins, but a sumtree.py of other text still does not.
    equivalences = run_folders.read_equivalences(equivalence_file(NEW_IS_OLD))
    _, refused = run_folders.pool_runs([root], equivalences)
    assert [(os.path.basename(path), reason) for path, reason in refused] == [
        (
            os.path.basename(other_tree),
            f"sumtree.py tree-2 differs from {TREE} (not recorded as equivalent) (kept: 4 runs)",
        )
    ]


def test_an_added_flag_away_from_its_old_value_is_not_pooled(tmp_path):
    root = str(tmp_path)
    old_runs(root)
    new_run(root, 3)
    other = new_run(root, 4)
    edit_config(other, random_steps=1000)
    equivalences = run_folders.read_equivalences(equivalence_file(NEW_IS_OLD))
    _, refused = run_folders.pool_runs([root], equivalences)
    assert [(os.path.basename(path), reason) for path, reason in refused] == [
        (os.path.basename(other), "flags differ: random_steps=1000 (kept: 3 runs)")
    ]


def test_a_run_with_uncommitted_changes_to_an_imported_file_is_refused(tmp_path):
    root = str(tmp_path)
    run = new_run(root, 1)
    with open(os.path.join(run, "config.json")) as f:
        provenance = json.load(f)["provenance"]
    edit_config(run, provenance=provenance | {"dirty": ["sumtree.py"]})
    assert refusals(root) == {
        os.path.basename(run): "provenance dirty: sumtree.py had uncommitted changes"
    }


def test_the_equivalence_file_is_read_from_its_path_and_may_be_absent(tmp_path):
    path = tmp_path / "equivalent_versions.json"
    assert run_folders.read_equivalences(path) == run_folders.Equivalences()  # absent: none
    path.write_text(json.dumps(equivalence_file(NEW_IS_OLD)))
    equivalences = run_folders.read_equivalences(path)
    assert equivalences.canonical("ddpg_per_rank.py", NEW) == OLD
    assert equivalences.canonical("ddpg_uniform.py", NEW) == NEW  # another file: not the same
    assert equivalences.added_flags["ddpg_per_rank.py", OLD] == {"random_steps": 0}
    assert equivalences.legacy_files == {"sumtree.py": TREE}


@pytest.mark.parametrize(
    "entries, message",
    [
        ([NEW_IS_OLD, ("ddpg_per_rank.py", OLD, NEW, {})], "form a cycle"),
        ([NEW_IS_OLD, ("ddpg_per_rank.py", NEW, NEWER, {})], "the same as two blobs"),
        (
            [NEW_IS_OLD, ("ddpg_per_rank.py", NEWER, NEW, {"random_steps": 5})],
            "two values for added flag random_steps",
        ),
    ],
)
def test_an_equivalence_file_that_cannot_be_used_is_an_error(entries, message):
    with pytest.raises(run_folders.EquivalenceError, match=message):
        run_folders.read_equivalences(equivalence_file(*entries))
    with pytest.raises(run_folders.EquivalenceError, match="lacks same_as"):
        run_folders.read_equivalences({"equivalent": [{"file": "a.py", "blob": "b"}]})


def test_the_command_exits_2_on_an_unreadable_equivalence_file(tmp_path, monkeypatch, capsys):
    root = str(tmp_path / "runs")
    make_run(root, "ddpg_uniform", 1, [1.0] * 5)
    bad = tmp_path / "equivalent_versions.json"
    bad.write_text("{not json")
    monkeypatch.setattr(cli, "EQUIVALENCES", bad)
    with pytest.raises(SystemExit) as exit:
        analyze.main([root, "--out", str(tmp_path / "out"), "--reps", "10"])
    assert exit.value.code == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert line.split(": error: ", 1)[1].startswith(
        f"{os.path.relpath(bad)}: unreadable (JSONDecodeError"
    )
    assert not (tmp_path / "out").exists()


def test_pooled_runs_on_other_package_versions_or_cpus_get_one_line(tmp_path):
    root = str(tmp_path)
    for seed, torch in [(1, "2.13.0"), (2, "2.12.0")]:
        run = new_run(root, seed)
        with open(os.path.join(run, "config.json")) as f:
            provenance = json.load(f)["provenance"]
        machine = {"versions": {"python": "3.11.7", "torch": torch}, "cpu": "Xeon"}
        edit_config(run, provenance=provenance | machine)
    pools, refused = run_folders.pool_runs([root])
    assert refused == []
    markdown = analyze.results_markdown(measures.in_order(pools), refused, "cmd", 100, 0)
    line = "Pooled runs that ran on different package versions or CPUs. "
    line += "Every task and variant: torch 2.12.0, 2.13.0."
    assert markdown.splitlines().count(line) == 1
    for seed, cpu in [(1, "Xeon"), (2, "EPYC")]:  # uniform's differ otherwise: a clause each
        run = make_run(root, "ddpg_uniform", seed, RANK, random_steps=0)
        with open(os.path.join(run, "config.json")) as f:
            provenance = json.load(f)["provenance"]
        edit_config(run, provenance=provenance | {"versions": {"torch": "2.13.0"}, "cpu": cpu})
    pools, refused = run_folders.pool_runs([root])
    markdown = analyze.results_markdown(measures.in_order(pools), refused, "cmd", 100, 0)
    line = "Pooled runs that ran on different package versions or CPUs. "
    line += f"{ENV} uniform: cpu EPYC, Xeon. {ENV} PER, rank-based: torch 2.12.0, 2.13.0."
    assert markdown.splitlines().count(line) == 1, markdown
    legacy = str(tmp_path / "legacy")
    old_runs(legacy)  # the committed runs record neither: nothing to say
    pools, refused = run_folders.pool_runs([legacy])
    markdown = analyze.results_markdown(measures.in_order(pools), refused, "cmd", 100, 0)
    assert "package versions" not in markdown


# ---------------------------------------------------------------- a user's own runs


def test_runs_without_provenance_are_analysed_and_marked(tmp_path):
    root = tmp_path / "runs"
    for seed in (1, 2):
        make_run(str(root), "ddpg_uniform", seed, UNIFORM[seed], provenance=False)
        make_run(str(root), "ddpg_per_rank", seed, RANK, provenance=False)
    result = analyze_command(str(root))  # no flags: the output goes into runs/_analysis
    out = root / "_analysis"
    assert result.returncode == 0, result.stderr
    assert f"wrote {out / 'results.md'}" in result.stdout.splitlines()
    warning = (
        f"The runs of {ENV} uniform, {ENV} PER, rank-based carry no provenance (no record of "
        "the code they ran: they were not made by the sweep, python -m sweep); they are never pooled with "
        "runs that have one"
    )
    assert result.stderr.splitlines() == [f"warning: {warning}"]
    markdown = (out / "results.md").read_text()
    assert f"**No provenance.** {warning}." in markdown
    assert f"| {ENV} | uniform | 1, 2 | none (no provenance) |" in markdown


def test_runs_without_provenance_are_never_pooled_with_runs_that_have_it(tmp_path):
    root = str(tmp_path)
    for seed in (1, 2):
        make_run(root, "ddpg_uniform", seed, UNIFORM[seed])
    bare = [make_run(root, "ddpg_uniform", s, [1.0] * 5, provenance=False) for s in (3, 4, 5)]
    reason = "no provenance, and runs with provenance are used (kept: 2 runs)"
    assert refusals(root) == {os.path.basename(run): reason for run in bare}  # though more


def test_a_single_run_of_a_task_without_a_threshold_gives_its_curves_and_numbers(tmp_path):
    root = tmp_path / "runs"
    make_run(str(root), "ddpg_uniform", 1, [-900.0, -500.0, -200.0, -150.0, -160.0],
             env_id="Pendulum-v1", provenance=False)  # fmt: skip
    result = analyze_command(str(root))
    assert result.returncode == 0, result.stderr
    out = root / "_analysis"
    assert {p.name for p in out.iterdir()} == {
        "results.md",
        "learning_curves.png",
        "replay_diagnostics.png",
    }
    assert "no task has a threshold: no threshold_reached.png" in result.stderr
    markdown = (out / "results.md").read_text()
    assert "### Pendulum-v1: 5,000 steps, threshold none (task not in THRESHOLDS)" in markdown
    row = table_row(markdown, "### Pendulum-v1", "uniform")
    assert row[1:] == ["1", "-170 (no CI: 1 seed)", "-382 (no CI: 1 seed)", "2 (no CI: 1 seed)"]
    assert "No task has a threshold (THRESHOLDS)." in markdown


# ---------------------------------------------------------------- the committed runs


def test_every_committed_run_has_provenance_without_uncommitted_changes():
    # So the committed analysis refuses no run for its provenance, and marks none as without.
    configs = sorted((REPO / "sweep" / "paper").glob("*/config.json"))
    assert len(configs) >= 105
    for path in configs:
        provenance = json.loads(path.read_text()).get("provenance")
        assert provenance is not None, path
        assert run_folders.provenance_refusal(provenance) is None, path


# ---------------------------------------------------------------- pooling by another key


def test_pool_by_pools_each_key_by_the_rules_of_pool_runs(tmp_path):
    root = str(tmp_path)
    old_runs(root, seeds=(1, 2))
    low_tau = [
        make_run(root, "ddpg_per_rank", seed, RANK, blob=OLD, tau=0.001, unix_time=2000 + seed)
        for seed in (1, 2)
    ]
    again = make_run(root, "ddpg_per_rank", 2, RANK, blob=OLD, tau=0.001, unix_time=3000)
    other_code = make_run(root, "ddpg_per_rank", 3, RANK, blob=NEW, tau=0.001)
    runs, refused = run_folders.usable_runs([root])
    assert refused == [] and len(runs) == 6
    groups, refused = run_folders.pool_by(runs, lambda run: str(run.flags.get("tau", "none")))
    assert list(groups) == ["0.001", "none"]  # in key order
    assert [run.path for run in groups["0.001"]] == [low_tau[0], again]  # seed 2: the newest
    assert [run.seed for run in groups["none"]] == [1, 2]
    assert refused == [
        (
            other_code,
            f"ddpg_per_rank.py {NEW} differs from {OLD} (not recorded as equivalent) "
            "(kept: 3 runs)",
        ),
        (low_tau[1], "another run of seed 2 is newer"),
    ]
    # pool_runs keeps one group per (env_id, script), the largest: the three runs at tau 0.001.
    pools, refused = run_folders.pool_runs([root])
    assert [run.path for run in pools[ENV]["ddpg_per_rank"]] == [low_tau[0], again]
    assert len(refused) == 4


def test_flag_option_writes_flags_as_on_the_command_line():
    flag_option = run_folders.flag_option
    assert flag_option("critic_l2", 0.0) == "--critic-l2 0"
    assert flag_option("output_init", 0.0577) == "--output-init 0.0577"
    assert flag_option("buffer_size", 100000) == "--buffer-size 100000"
    assert flag_option("cuda", True) == "--cuda" and flag_option("cuda", False) == "--no-cuda"


# ---------------------------------------------------------------- logs the analysis must not guess at


def rewrite_steps(path, name, steps):
    """Give a run's log other global_step values, row by row (the rest of each row kept)."""
    with open(os.path.join(path, name), newline="") as f:
        header, *rows = list(csv.reader(f))
    rows = [[str(step), *row[1:]] for step, row in zip(steps, rows)]
    write_csv(os.path.join(path, name), {h: [r[i] for r in rows] for i, h in enumerate(header)})


@pytest.mark.parametrize(
    "name, steps, reason",
    [
        ("eval.csv", [1000, 2000, 2000, 4000, 5000], "eval.csv: steps not strictly increasing"),
        ("eval.csv", [1000, 3000, 2000, 4000, 5000], "eval.csv: steps not strictly increasing"),
        ("eval.csv", [1000, 2000, 3000, 4000, 6000], "eval.csv: step 6000 passes total_timesteps"),
        ("progress.csv", [100, 300, 200], "progress.csv: steps not strictly increasing"),
    ],
)
def test_logs_out_of_order_repeated_or_past_the_budget_are_refused(tmp_path, name, steps, reason):
    # One extra or misplaced row moves every statistic: the run is refused, by name and reason.
    root = str(tmp_path / "runs")
    bad = make_run(root, "ddpg_uniform", 1, [1.0] * 5)
    make_run(root, "ddpg_uniform", 2, [1.0] * 5)
    rewrite_steps(bad, name, steps)
    assert refusals(root)[os.path.basename(bad)].startswith(reason)
    assert run_folders.unusable(bad).startswith(reason)  # the sweep's test of done, the same


def test_every_run_like_folder_that_is_skipped_is_named(tmp_path):
    root = tmp_path / "runs"
    make_run(str(root), "ddpg_uniform", 1, [1.0] * 5)
    bare = root / f"{ENV}__ddpg_uniform__2__1002"
    bare.mkdir()  # a run folder without config.json
    odd = root / "copy of a run"
    odd.mkdir()
    (odd / "eval.csv").write_text("global_step,eval_return_mean\n")
    result = analyze_command(str(root), "--out", str(tmp_path / "out"))
    assert result.returncode == 0, result.stderr
    assert f"skip {bare}: a run folder without config.json" in result.stderr.splitlines()
    named = f"skip {odd}: holds eval.csv but is not named env__script__seed__time"
    assert named in result.stderr.splitlines()
    table = (tmp_path / "out" / "results.md").read_text()
    assert f"- `{bare.name}`: a run folder without config.json" in table


def test_a_missing_replay_counts_file_is_refused_where_the_run_logs_the_diagnostics(tmp_path):
    root = str(tmp_path / "runs")
    path = make_run(root, "ddpg_uniform", 1, [1.0] * 5)
    os.remove(os.path.join(path, "replay_counts.csv"))
    assert refusals(root)[os.path.basename(path)].startswith("replay_counts.csv is missing")


def test_the_analysis_does_not_depend_on_runs_dir(tmp_path):
    # runs_dir records where a run was written (an absolute path of another machine, in older
    # runs): two copies of the same runs that differ in it give the same table.
    tables = []
    for runs_dir in ["/home/someone/else", "sweep/paper"]:
        root = tmp_path / runs_dir.replace("/", "_")
        for seed in (1, 2):
            make_run(str(root), "ddpg_uniform", seed, [1.0, 2.0, 3.0, 4.0, 5.0 * seed])
            make_run(str(root), "ddpg_per_rank", seed, [2.0] * 5)
        for config in root.glob("*/config.json"):
            content = json.loads(config.read_text())
            config.write_text(json.dumps(content | {"runs_dir": runs_dir}))
        assert analyze_command(str(root), "--out", str(tmp_path / "out")).returncode == 0
        text = (tmp_path / "out" / "results.md").read_text()
        tables.append(text.split("\n", 4)[4])  # all but the heading and the Made-by line
    assert tables[0] == tables[1]


def test_an_out_that_cannot_be_written_or_fills_up_is_one_line(tmp_path):
    root = str(tmp_path / "runs")
    make_run(root, "ddpg_uniform", 1, [1.0] * 5)
    (tmp_path / "file").write_text("")
    below_a_file = analyze_command(root, "--out", str(tmp_path / "file" / "out"))
    assert below_a_file.returncode == 2 and "Traceback" not in below_a_file.stderr
    assert below_a_file.stderr.splitlines()[-1].endswith("/file/out: Not a directory")
    full = tmp_path / "full"
    full.mkdir()
    (full / "results.md.part").symlink_to("/dev/full")  # every write to it: no space left
    filled = analyze_command(root, "--out", str(full))
    assert filled.returncode == 1 and "Traceback" not in filled.stderr
    last = filled.stderr.splitlines()[-1]
    assert last.endswith(f"cannot write {full / 'results.md'}: No space left on device")
    assert not (full / "results.md").exists() and not (full / "results.md.part").exists()
