"""Steps per second of the three scripts on Hopper-v5, and what prioritized replay costs.

    python -m benchmarks.bench_sps            # about 15 minutes on 2 cores
    python -m benchmarks.bench_sps --quick    # one round, shorter runs
    python -m benchmarks.bench_sps --baseline HEAD~1   # also the scripts as at a revision

Three measurements, all in this one run, so that their ratios share the machine's state:

1. End to end: each script as a subprocess for `learning_starts + steps` steps, at the paper's
   defaults and at buffer 1e6 / batch 256. Steady-state SPS comes from two rows of progress.csv
   after learning has started (its `sps` column is a running average, so the wall time at a row is
   global_step / sps). The scripts alternate, round after round, in a rotating order. Each
   script's SPS is the median of its rounds, and PER / uniform the median of the rounds' ratios.
2. The floor: a bare PyTorch loop of the same networks and update on random tensors (no
   environment, no replay), the least a training step can cost here.
3. Replay at a full buffer. A short end-to-end run never fills a 1e6 buffer, and the rank-based
   structure's cost grows with the number stored. So each buffer is also filled to capacity with
   random transitions and timed in-process on what a step asks of it: add one transition, sample a
   batch, update its priorities. Its cost above uniform's, added to uniform's measured time per
   step, gives the projected PER / uniform ratio at a full buffer.

The floor and the full-buffer timings import the scripts' own Actor, QNetwork and ReplayBuffer:
they are what is timed, not borrowed helpers.

With --baseline REV, the three scripts (and sumtree.py) as they were at git revision REV run in
every round too, in the same rotation, so that a change's cost is measured in the same run as the
change: each script's SPS now / at REV, and PER / uniform at REV, medians of the rounds' ratios.
"""

import copy
import csv
import glob
import importlib
import json
import os
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time

import numpy as np
import torch

from plots import cli, provenance
from plots.provenance import SCRIPTS

ROOT = str(provenance.ROOT)
BARS = {"defaults (buffer 1e4, batch 32)": 0.95, "buffer 1e6, batch 256": 0.90}  # PER / uniform
ENV_ID = "Hopper-v5"
BASELINE_DIR = tempfile.mkdtemp(prefix="bench-baseline-")  # scripts of --baseline REV
OBS_DIM, ACTION_DIM = 11, 3  # Hopper-v5


def steady_sps(progress_csv, after_step):
    """SPS between the first row past after_step and the last row."""
    with open(progress_csv) as f:
        rows = [(int(r["global_step"]), float(r["sps"])) for r in csv.DictReader(f)]
    rows = [row for row in rows if row[0] > after_step]
    (s1, sps1), (s2, sps2) = rows[0], rows[-1]
    return (s2 - s1) / (s2 / sps2 - s1 / sps1)


def script_file(script):
    """scripts are named `name` (the working tree) or `name@REV` (extracted by at_revision)."""
    name, _, rev = script.partition("@")
    return os.path.join(BASELINE_DIR if rev else ROOT, f"{name}.py")


def at_revision(rev, names):
    """Extract the files `names` as they were at git revision rev into BASELINE_DIR."""
    archive = subprocess.run(
        ["git", "-C", ROOT, "archive", "--format=tar", rev, *names], capture_output=True
    )
    if archive.returncode:
        cli.fail(f"--baseline {rev}: {archive.stderr.decode().strip()}")
    with tempfile.TemporaryFile() as f:
        f.write(archive.stdout)
        f.seek(0)
        tarfile.open(fileobj=f).extractall(BASELINE_DIR, filter="data")


def run_script(script, flags, learning_starts, steps, threads):
    with tempfile.TemporaryDirectory() as runs_dir:
        command = [sys.executable, script_file(script), "--env-id", ENV_ID]
        command += ["--total-timesteps", str(learning_starts + steps), "--runs-dir", runs_dir]
        command += ["--learning-starts", str(learning_starts), "--eval-every", "10000000"]
        command += ["--eval-episodes", "1", "--threads", str(threads)] + flags
        subprocess.run(command, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        (progress,) = glob.glob(os.path.join(runs_dir, "*", "progress.csv"))
        return steady_sps(progress, learning_starts + 200)  # skip the first updates' warm-up


def floor_step_time(batch_size, threads, steps=1000):
    """Seconds per update of a bare loop: the same networks and losses, random tensors."""
    torch.set_num_threads(threads)
    torch.set_flush_denormal(True)  # as the scripts do
    ddpg = importlib.import_module("ddpg_uniform")
    actor = ddpg.Actor(OBS_DIM, -np.ones(ACTION_DIM), np.ones(ACTION_DIM))
    qf = ddpg.QNetwork(OBS_DIM, ACTION_DIM)
    actor_target, qf_target = copy.deepcopy(actor), copy.deepcopy(qf)
    actor_optimizer = torch.optim.Adam(actor.parameters(), lr=1e-4, fused=True)
    qf_optimizer = torch.optim.Adam(qf.parameters(), lr=1e-3, weight_decay=0.02, fused=True)
    obs, next_obs = torch.randn(batch_size, OBS_DIM), torch.randn(batch_size, OBS_DIM)
    actions, rewards = torch.rand(batch_size, ACTION_DIM) * 2 - 1, torch.randn(batch_size)

    def update():
        with torch.no_grad():
            target_q = rewards + 0.99 * qf_target(next_obs, actor_target(next_obs))
        qf_loss = (target_q - qf(obs, actions)).pow(2).mean()
        qf_optimizer.zero_grad()
        qf_loss.backward()
        qf_optimizer.step()
        actor_loss = -qf(obs, actor(obs)).mean()
        actor_optimizer.zero_grad()
        actor_loss.backward(inputs=list(actor.parameters()))
        actor_optimizer.step()
        with torch.no_grad():
            for online, target in ((actor, actor_target), (qf, qf_target)):
                for p, p_target in zip(online.parameters(), target.parameters()):
                    p_target.lerp_(p, 0.01)

    for _ in range(100):
        update()
    start = time.perf_counter()
    for _ in range(steps):
        update()
    return (time.perf_counter() - start) / steps


def replay_step_time(script, buffer_size, batch_size, steps=2000):
    """Seconds per step spent in the replay buffer of a full buffer: add, sample, update."""
    module = importlib.import_module(script)
    rb = module.ReplayBuffer(buffer_size, OBS_DIM, ACTION_DIM, seed=0)
    rng = np.random.default_rng(0)
    rb.observations[:] = rng.standard_normal(rb.observations.shape)
    rb.next_observations[:] = rng.standard_normal(rb.next_observations.shape)
    rb.pos, rb.full = 0, True
    prioritized = hasattr(rb, "update_priorities")
    if prioritized:  # every slot gets a priority, as after a long run
        rb.update_priorities(np.arange(buffer_size), rng.standard_normal(buffer_size))
    transition = (np.zeros(OBS_DIM), np.zeros(ACTION_DIM), 0.0, np.zeros(OBS_DIM), False)
    td_errors = torch.randn(steps, batch_size)

    def step(i):
        rb.add(*transition)
        if prioritized:
            batch, weights, indices = rb.sample(batch_size, 0.5)
            rb.update_priorities(indices, td_errors[i])
        else:
            rb.sample(batch_size)

    for i in range(200):
        step(i)
    start = time.perf_counter()
    for i in range(steps):
        step(i)
    return (time.perf_counter() - start) / steps


def main():
    cli.PROG = "benchmarks.bench_sps"
    parser = cli.Parser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="one round of shorter runs")
    parser.add_argument("--threads", type=int, default=1, help="torch threads of every run")
    parser.add_argument("--baseline", metavar="REV", help="also run the scripts as at REV")
    parser.add_argument("--rounds", type=int, help="rounds of every configuration (default 5)")
    parser.add_argument(
        "--only",
        choices=["defaults", "large"],
        help="one configuration only: the defaults, or buffer 1e6 / batch 256",
    )
    args = parser.parse_args()
    scripts = list(SCRIPTS)
    if args.baseline:
        at_revision(args.baseline, [f"{script}.py" for script in SCRIPTS] + ["sumtree.py"])
        scripts += [f"{script}@{args.baseline}" for script in SCRIPTS]
    rounds, steps = (1, 1500) if args.quick else (5, 3000)
    rounds = args.rounds or rounds
    configs = {
        "defaults (buffer 1e4, batch 32)": ([], 10_000, 32),
        "buffer 1e6, batch 256": (
            ["--buffer-size", "1000000", "--batch-size", "256"],
            1_000_000,
            256,
        ),
    }
    if args.only:
        configs = dict([list(configs.items())[0 if args.only == "defaults" else 1]])
    learning_starts = 640
    print(f"provenance: {json.dumps(provenance.record(SCRIPTS))}")
    print(f"{ENV_ID}, torch {torch.__version__}, {args.threads} thread(s), {os.cpu_count()} CPUs")
    for name, (flags, buffer_size, batch_size) in configs.items():
        sps = {script: [] for script in scripts}
        for r in range(rounds):
            # Alternate, so that drift in the machine hits all scripts alike, and rotate, so
            # that no script always runs first.
            k = r % len(scripts)
            for script in scripts[k:] + scripts[:k]:
                sps[script].append(run_script(script, flags, learning_starts, steps, args.threads))
        median = {script: statistics.median(values) for script, values in sps.items()}
        # PER / uniform within each round, where the two ran minutes apart; then the median.
        ratio = {
            script: statistics.median(p / u for p, u in zip(sps[script], sps["ddpg_uniform"]))
            for script in scripts
        }
        floor = floor_step_time(batch_size, args.threads)
        replay = {script: replay_step_time(script, buffer_size, batch_size) for script in SCRIPTS}
        uniform_step = 1 / median["ddpg_uniform"]
        print(f"\n{name}: {rounds} rounds of {steps} steps after {learning_starts}")
        print(f"  floor (bare update loop): {floor * 1e3:.2f} ms per step")
        header = "script", "SPS", "ms/step", "x floor", "PER/uniform", "full-buffer replay ms"
        print("  {:<24}{:>8}{:>9}{:>9}{:>13}{:>23}   SPS of each round".format(*header))
        for script in SCRIPTS:
            step = 1 / median[script]
            rounds_sps = " ".join(f"{value:.1f}" for value in sps[script])
            print(
                f"  {script:<24}{median[script]:8.1f}{step * 1e3:9.2f}{step / floor:9.2f}"
                f"{ratio[script]:13.3f}{replay[script] * 1e3:23.3f}   {rounds_sps}"
            )
        for script in SCRIPTS[1:]:
            extra = replay[script] - replay["ddpg_uniform"]
            projected = uniform_step / (uniform_step + extra)
            verdict = "PASS" if min(ratio[script], projected) >= BARS[name] else "FAIL"
            print(
                f"  {script} / uniform: {ratio[script]:.3f} measured (median of the rounds),"
                f" {projected:.3f} projected at a full buffer; bar >= {BARS[name]}: {verdict}"
            )
        if args.baseline:
            print(f"  at {args.baseline}:")
            old_uniform = sps[f"ddpg_uniform@{args.baseline}"]
            for script in SCRIPTS:
                old = sps[f"{script}@{args.baseline}"]
                now = statistics.median(n / o for n, o in zip(sps[script], old))
                per = statistics.median(o / u for o, u in zip(old, old_uniform))
                print(
                    f"  {script:<24}{statistics.median(old):8.1f} SPS, now / then {now:.3f},"
                    f" PER / uniform then {per:.3f}   " + " ".join(f"{v:.1f}" for v in old)
                )
        two = statistics.median(
            run_script("ddpg_uniform", flags, learning_starts, steps, threads=2)
            for _ in range(rounds)
        )
        speedup = two / median["ddpg_uniform"]
        print(f"  ddpg_uniform with 2 torch threads: {two:.1f} SPS ({speedup:.2f}x)")


if __name__ == "__main__":
    main()
