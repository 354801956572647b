"""The analysis: every table and figure of the reproduction from the run folders.

Run from the repository root as `python -m plots COMMAND ...` (`python -m plots --help` lists
the commands). The library under the commands, one module per job:

- run_folders: finding, reading, refusing and pooling run folders (the only reader of
  config.json, progress.csv and eval.csv; the sweep asks it whether a run is done);
- estimators: IQM, probability of improvement, the stratified bootstrap;
- measures: the variants, the thresholds, what a run scored, how a cell reads;
- cli: the error line, the seed syntax, the report scaffold (--out, --reps, whole files);
- figures: the curves and their bands;
- envs: a run's environments as the scripts make them, and one episode played;
- provenance: git, blobs, imported files, the machine, a script's Args.

Each command is a module of its own that no other imports: analyze, anchor, sensitivity,
corner_policy, policy_probe, preset_power, per_sampling, bootstrap_coverage, and regenerate
(`all`).
"""
