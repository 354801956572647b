"""Plot evaluation returns of finished or running runs, one panel per environment.

    python plots/plot_learning_curves.py runs --out plots/learning_curves.png

Reads every `{env_id}__{script}__{seed}__{time}/eval.csv` below the given folders. Each script is
one line: the mean over its seeds of the evaluation return, with the range over seeds shaded
(seeds are aligned on the evaluation steps they all reached).
"""

import argparse
import csv
import glob
import os
import sys
from collections import defaultdict

import matplotlib

matplotlib.use("Agg")  # files only, no display needed
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

LABELS = {
    "ddpg_uniform": "uniform",
    "ddpg_per_proportional": "PER, proportional",
    "ddpg_per_rank": "PER, rank-based",
}


def read_runs(folders):
    """{env_id: {script: [(steps, returns) per seed]}}"""
    curves = defaultdict(lambda: defaultdict(list))
    for folder in folders:
        for path in sorted(glob.glob(os.path.join(folder, "**", "eval.csv"), recursive=True)):
            parts = os.path.basename(os.path.dirname(path)).split("__")
            if len(parts) != 4:
                continue
            env_id, script = parts[0], parts[1]
            with open(path) as f:
                rows = list(csv.DictReader(f))
            if rows:
                steps = np.array([int(r["global_step"]) for r in rows])
                returns = np.array([float(r["eval_return_mean"]) for r in rows])
                curves[env_id][script].append((steps, returns))
    return curves


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folders", nargs="+", help="folders that hold run folders")
    parser.add_argument("--out", default="learning_curves.png", help="the PNG to write")
    args = parser.parse_args()
    curves = read_runs(args.folders)
    if not curves:
        print(f"error: no eval.csv of a run below {' '.join(args.folders)}", file=sys.stderr)
        sys.exit(2)
    fig, axes = plt.subplots(1, len(curves), figsize=(5 * len(curves), 3.6), squeeze=False)
    for ax, (env_id, scripts) in zip(axes[0], sorted(curves.items())):
        for script, runs in sorted(scripts.items()):
            length = min(len(steps) for steps, _ in runs)
            steps = runs[0][0][:length]
            returns = np.stack([r[:length] for _, r in runs])
            label = f"{LABELS.get(script, script)} ({len(runs)} seed{'s' * (len(runs) > 1)})"
            ax.plot(steps, returns.mean(0), label=label)
            if len(runs) > 1:
                ax.fill_between(steps, returns.min(0), returns.max(0), alpha=0.2)
        ax.set_title(env_id)
        ax.set_xlabel("environment steps")
        ax.set_ylabel("evaluation return")
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(args.out, dpi=120)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
