"""Where a training step's time goes, section by section, inside the scripts' own loop.

    python -m benchmarks.step_sections                # Hopper-v5 at the defaults, about 6 minutes
    python -m benchmarks.step_sections --rounds 1 --steps 1000

Each script runs in a process of its own, one torch thread, for `learning_starts + steps` steps on
Hopper-v5 at its defaults, by runpy: the script's own text, nothing copied. What it calls is timed
where the loop calls it. The replay buffer's methods are wrapped as Python builds the ReplayBuffer
class the script defines (builtins.__build_class__); the environment's step, the backward passes
and Adam's steps are wrapped in their libraries before the script starts. A step after learning
starts is split into:

- `add`, `sample`, `ages`, `update_priorities`: the buffer's calls (`sample` holds, with PER, the
  walk over the priorities and the importance weights; `ages` is a diagnostic all three log;
  `update_priorities` is PER's alone);
- `env.step`, `backward`, `Adam.step`: the environment, the two backward passes, the two
  optimizer steps;
- the rest: the forward passes, the actor's action and its noise, the target update, the
  logging and the loop itself.

The window opens at the 201st `sample` call and closes at the end of the last timed call, so the
start-up, the first updates (where numba compiles the priority structures) and the final
evaluation are left out. The scripts alternate, round after round, in a rotating order, as in
bench_sps. Each cell is the median over the rounds, in microseconds a step, and PER's excess over
uniform's. A shared machine's speed drifts between runs by more than PER costs, and the drift shows
in the sections that do the same work in all three scripts (the environment, the backward passes,
Adam's steps): their time in the PER run over their time in the uniform run of the same round.
Dividing it out of that round's PER / uniform gives the ratio with the drift taken out, on the
assumption that the drift slows every section alike.
"""

import argparse
import builtins
import functools
import json
import os
import runpy
import statistics
import subprocess
import sys
import tempfile
import time

from plots import cli, provenance
from plots.provenance import ROOT, SCRIPTS

ENV_ID = "Hopper-v5"
LEARNING_STARTS = 640
WARM_UP = 200  # updates left out first: the compiled priority structures compile on first use
BUFFER = ["add", "sample", "ages", "update_priorities"]
LIBRARIES = ["env.step", "backward", "Adam.step"]
ROWS = [*BUFFER, *LIBRARIES, "rest", "step"]


class Clock:
    """Seconds spent in each timed call, within the window; the window opens at the start of
    the (WARM_UP + 1)-th `sample` call and ends at the end of the latest timed call."""

    def __init__(self):
        self.seconds = dict.fromkeys(BUFFER + LIBRARIES, 0.0)
        self.samples, self.start, self.end = 0, None, None

    def wrap(self, owner, attribute, section):
        method = getattr(owner, attribute)

        @functools.wraps(method)
        def timed(*args, **kwargs):
            start = time.perf_counter()
            if section == "sample":
                self.samples += 1
                if self.samples == WARM_UP + 1:
                    self.start = start
            result = method(*args, **kwargs)
            end = time.perf_counter()
            if self.start is not None:
                self.seconds[section] += end - start
                self.end = end
            return result

        setattr(owner, attribute, timed)


def child(script, steps):
    """Run the script with its calls timed; print the seconds of each section as one JSON line."""
    import gymnasium
    import torch

    clock = Clock()
    clock.wrap(gymnasium.wrappers.TimeLimit, "step", "env.step")  # what gym.make returns
    clock.wrap(torch.Tensor, "backward", "backward")
    clock.wrap(torch.optim.Adam, "step", "Adam.step")
    build_class = builtins.__build_class__

    def build_and_time(func, name, *bases, **kwargs):
        cls = build_class(func, name, *bases, **kwargs)
        if name == "ReplayBuffer":
            for method in BUFFER:
                if method in vars(cls):
                    clock.wrap(cls, method, method)
        return cls

    path = os.path.join(ROOT, f"{script}.py")
    with tempfile.TemporaryDirectory() as runs_dir:
        sys.argv = [path, "--env-id", ENV_ID, "--total-timesteps", str(LEARNING_STARTS + steps)]
        sys.argv += ["--learning-starts", str(LEARNING_STARTS), "--eval-every", "10000000"]
        sys.argv += ["--eval-episodes", "1", "--threads", "1", "--runs-dir", runs_dir]
        builtins.__build_class__ = build_and_time
        try:
            runpy.run_path(path, run_name="__main__")
        finally:
            builtins.__build_class__ = build_class
    updates = clock.samples - WARM_UP  # the window's steps: one sample call each
    found = {name: s / updates * 1e6 for name, s in clock.seconds.items()}
    found["step"] = (clock.end - clock.start) / updates * 1e6
    found["rest"] = found["step"] - sum(clock.seconds.values()) / updates * 1e6
    print(json.dumps(found))


def run_child(script, steps):
    """One timed run in a fresh process: microseconds a step of each section."""
    env = os.environ | {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "MUJOCO_GL": "egl"}
    command = [sys.executable, "-m", "benchmarks.step_sections", "--child", script]
    command += ["--steps", str(steps)]
    proc = subprocess.run(command, cwd=ROOT, env=env, capture_output=True, text=True)
    if proc.returncode:
        cli.fail(f"{script}: {(proc.stderr.strip().splitlines() or ['no output'])[-1]}", code=1)
    return json.loads(proc.stdout.splitlines()[-1])


def same_work(sections):
    """Microseconds of the calls that do the same work in all three scripts: the environment,
    the backward passes, Adam's steps. Their ratio between two runs is the machine's drift."""
    return sum(sections[name] for name in LIBRARIES)


def main():
    cli.PROG = "benchmarks.step_sections"
    parser = cli.Parser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=5, help="rounds of every script")
    parser.add_argument("--steps", type=int, default=4000, help="steps after learning starts")
    parser.add_argument("--child", choices=SCRIPTS, help=argparse.SUPPRESS)  # one timed run
    args = parser.parse_args()
    if args.rounds < 1 or args.steps <= WARM_UP:
        cli.fail(f"--rounds must be >= 1 and --steps > {WARM_UP}")
    if args.child:
        return child(args.child, args.steps)
    print(f"provenance: {json.dumps(provenance.record(SCRIPTS))}")
    print(f"{ENV_ID}, defaults, one thread, {args.rounds} rounds of {args.steps} steps after")
    print(f"learning starts at {LEARNING_STARTS}, the first {WARM_UP} of them left out;")
    print("microseconds a step, the median of the rounds")
    found = {script: [] for script in SCRIPTS}
    for r in range(args.rounds):
        k = r % len(SCRIPTS)  # rotate, so that no script always runs first
        for script in SCRIPTS[k:] + SCRIPTS[:k]:
            found[script].append(run_child(script, args.steps))
    median = {s: {row: statistics.median(r[row] for r in found[s]) for row in ROWS} for s in found}
    uniform = median["ddpg_uniform"]
    header = f"{'section':<20}{'uniform':>10}"
    for script in SCRIPTS[1:]:
        header += f"{script.removeprefix('ddpg_per_'):>14}{'- uniform':>11}"
    print("\n" + header)
    for row in ROWS:
        line = f"{row:<20}{uniform[row]:10.1f}"
        for script in SCRIPTS[1:]:
            line += f"{median[script][row]:14.1f}{median[script][row] - uniform[row]:+11.1f}"
        print(line)
    print()
    for script in SCRIPTS[1:]:
        pairs = list(zip(found[script], found["ddpg_uniform"]))
        ratio = statistics.median(u["step"] / p["step"] for p, u in pairs)
        drift = [same_work(p) / same_work(u) for p, u in pairs]
        corrected = statistics.median(u["step"] / p["step"] * d for (p, u), d in zip(pairs, drift))
        print(f"{script} / uniform, steps per second in the window: {ratio:.3f}")
        rounds = " ".join(f"{d:.3f}" for d in drift)
        print(f"  the same work, PER's time / uniform's, each round: {rounds}")
        print(f"  steps per second with that drift taken out: {corrected:.3f}")
    for script in SCRIPTS:
        steps = " ".join(f"{r['step']:.0f}" for r in found[script])
        print(f"{script}, microseconds a step in each round: {steps}")


if __name__ == "__main__":
    main()
