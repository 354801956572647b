"""Where a training step's time goes: one script under torch.profiler, in-process.

    python -m benchmarks.profile_step ddpg_per_rank --steps 3000 [--batch-size 256 ...]

Runs the script's own main loop (runpy, so nothing is copied), with the given extra flags, for
`--steps` steps on Hopper-v5, and prints the operators that took the most CPU time. Learning starts
at step 640, so most of the profile is steady state.
"""

import json
import os
import runpy
import sys
import tempfile

from torch.profiler import ProfilerActivity, profile

from plots import cli, provenance
from plots.provenance import ROOT, SCRIPTS


def main():
    cli.PROG = "benchmarks.profile_step"
    parser = cli.Parser(description=__doc__.splitlines()[0])
    parser.add_argument("script", choices=SCRIPTS)
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--rows", type=int, default=25, help="operators to list")
    args, script_flags = parser.parse_known_args()
    print(f"provenance: {json.dumps(provenance.record([args.script]))}")
    path = os.path.join(ROOT, f"{args.script}.py")
    with tempfile.TemporaryDirectory() as runs_dir:
        sys.argv = [path, "--env-id", "Hopper-v5", "--total-timesteps", str(args.steps)]
        sys.argv += ["--eval-every", str(10 * args.steps), "--eval-episodes", "1"]
        sys.argv += ["--runs-dir", runs_dir] + script_flags
        with profile(activities=[ProfilerActivity.CPU]) as prof:
            runpy.run_path(path, run_name="__main__")
    print(prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=args.rows))
    total = sum(event.self_cpu_time_total for event in prof.key_averages())
    print(f"total self CPU time of torch operators: {total / 1e6:.2f} s over {args.steps} steps")


if __name__ == "__main__":
    main()
