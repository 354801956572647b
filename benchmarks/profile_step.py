"""Where a training step's time goes: one script under torch.profiler, in-process.

    python benchmarks/profile_step.py ddpg_per_rank --steps 3000 [--batch-size 256 ...]

Runs the script's own main loop (runpy, so nothing is copied), with the given extra flags, for
`--steps` steps on Hopper-v5, and prints the operators that took the most CPU time. Learning starts
at step 640, so most of the profile is steady state.
"""

import argparse
import os
import runpy
import sys
import tempfile

from torch.profiler import ProfilerActivity, profile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "script", choices=["ddpg_uniform", "ddpg_per_proportional", "ddpg_per_rank"]
    )
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--rows", type=int, default=25, help="operators to list")
    args, script_flags = parser.parse_known_args()
    path = os.path.join(ROOT, f"{args.script}.py")
    with tempfile.TemporaryDirectory() as runs_dir:
        sys.argv = [path, "--env-id", "Hopper-v5", "--total-timesteps", str(args.steps)]
        sys.argv += ["--eval-every", str(10 * args.steps), "--eval-episodes", "1"]
        sys.argv += ["--runs-dir", runs_dir] + script_flags
        sys.path.insert(0, ROOT)
        with profile(activities=[ProfilerActivity.CPU]) as prof:
            runpy.run_path(path, run_name="__main__")
    print(prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=args.rows))
    total = sum(event.self_cpu_time_total for event in prof.key_averages())
    print(f"total self CPU time of torch operators: {total / 1e6:.2f} s over {args.steps} steps")


if __name__ == "__main__":
    main()
