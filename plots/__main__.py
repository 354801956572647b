"""python -m plots COMMAND [ARGS]: one of the analysis's commands (see plots/README.md)."""

import importlib
import sys

from plots import cli

COMMANDS = {
    "analyze": ("analyze", "the comparison of the three scripts: results.md and its figures"),
    "anchor": ("anchor", "our runs against Tianshou's published DDPG curves"),
    "sensitivity": ("sensitivity", "one hyperparameter at a time from the defaults"),
    "corner-policy": ("corner_policy", "which evaluations an actor stuck at a corner played"),
    "policy-probe": ("policy_probe", "what a saved actor does: bounds, reward parts"),
    "preset-power": ("preset_power", "how often a comparison would show on other seeds"),
    "per-sampling": ("per_sampling", "the teaching figure of rank-based sampling"),
    "bootstrap-coverage": ("bootstrap_coverage", "how often the nominal 95% intervals cover"),
    "all": ("regenerate", "every results file from the committed runs (--check: compare)"),
}


def main(argv):
    if not argv or argv[0] in ("-h", "--help"):
        print(__doc__.splitlines()[0] + "\n\ncommands:")
        for name, (_, what) in COMMANDS.items():
            print(f"  {name:<20} {what}")
        return 0 if argv else 2
    if argv[0] not in COMMANDS:
        cli.fail(f"no command {argv[0]!r}: one of {', '.join(COMMANDS)}")
    cli.PROG = f"plots {argv[0]}"
    importlib.import_module(f"plots.{COMMANDS[argv[0]][0]}").main(argv[1:])
    return 0


sys.exit(main(sys.argv[1:]))
