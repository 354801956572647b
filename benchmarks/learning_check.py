"""Learning check: each script on one environment for a fixed number of steps, one seed each.

    python benchmarks/learning_check.py --env-id InvertedPendulum-v5 --steps 30000

Runs the three scripts one after another with one torch thread each, into
benchmarks/results/learning_check/<env_id>/, and prints the evaluation returns. A script whose run already
finished (its eval.csv has the final step) is not run again, so an interrupted check resumes.
"""

import argparse
import csv
import glob
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCRIPTS = ["ddpg_uniform", "ddpg_per_proportional", "ddpg_per_rank"]


def finished_run(runs_dir, env_id, script, seed, steps):
    """The eval rows of a finished run of this script, or None."""
    for folder in sorted(glob.glob(os.path.join(runs_dir, f"{env_id}__{script}__{seed}__*"))):
        with open(os.path.join(folder, "eval.csv")) as f:
            rows = list(csv.DictReader(f))
        if rows and int(rows[-1]["global_step"]) == steps:
            return rows
    return None


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env-id", default="InvertedPendulum-v5")
    parser.add_argument("--steps", type=int, default=30_000)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--eval-every", type=int, default=5_000)
    args = parser.parse_args()
    runs_dir = os.path.join(ROOT, "benchmarks", "results", "learning_check", args.env_id)
    env = dict(os.environ, OMP_NUM_THREADS="1", MUJOCO_GL="egl")
    results = {}
    for script in SCRIPTS:
        rows = finished_run(runs_dir, args.env_id, script, args.seed, args.steps)
        if rows is None:
            command = [sys.executable, os.path.join(ROOT, f"{script}.py"), "--env-id", args.env_id]
            command += ["--seed", str(args.seed), "--total-timesteps", str(args.steps)]
            command += ["--eval-every", str(args.eval_every), "--runs-dir", runs_dir]
            subprocess.run(command, env=env, check=True, stderr=subprocess.DEVNULL)
            rows = finished_run(runs_dir, args.env_id, script, args.seed, args.steps)
        results[script] = rows
    steps = [row["global_step"] for row in results[SCRIPTS[0]]]
    print(f"{args.env_id}, seed {args.seed}: mean evaluation return (10 episodes) at each step")
    print(f"{'step':>8} " + " ".join(f"{s:>22}" for s in SCRIPTS))
    for i, step in enumerate(steps):
        cells = [f"{float(results[s][i]['eval_return_mean']):22.1f}" for s in SCRIPTS]
        print(f"{step:>8} " + " ".join(cells))


if __name__ == "__main__":
    main()
