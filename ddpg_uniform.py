"""DDPG with experience replay, for Hou et al., "Improving DDPG via Prioritized Experience Replay"
(2017): one of three scripts that are the same text except where their replay differs.

Uniform replay, the baseline: every stored transition is equally likely to be replayed, and every
replayed transition counts the same in the critic's loss.

Run:   python ddpg_uniform.py --env-id Hopper-v5 --seed 1
Diff:  diff ddpg_uniform.py ddpg_per_rank.py  shows everything prioritized replay changes.

DDPG (Lillicrap et al. 2016): the actor mu(s) acts, with Ornstein-Uhlenbeck noise added; the critic
Q(s, a) learns from minibatches of replayed transitions, towards r + gamma Q'(s', mu'(s')) of
target networks that follow it slowly, and the actor climbs the critic's gradient in a. The
defaults are the paper's (Sec. 3.1 and Algorithm 1). Where the script departs from the paper or
the authors' code, and why: README.md#deviations-from-the-paper-and-the-authors-code.
"""

import argparse
import contextlib
import copy
import csv
import dataclasses
import json
import math
import os
import shutil
import signal
import sys
import time
import warnings
from collections import Counter, defaultdict
from dataclasses import dataclass, field
from typing import NamedTuple


if __name__ == "__main__":  # from the first moment: the imports below take seconds

    def exit_on_signal(signum, frame):
        """Until the run sets its own: Ctrl-C or SIGTERM ends the program with one line."""
        os.write(2, b"interrupted\n" if signum == signal.SIGINT else b"terminated\n")
        # Not sys.exit: an import in progress can turn its exception into another (numpy's does).
        os._exit(128 + signum)

    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, exit_on_signal)

import gymnasium as gym
import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F
from tqdm import tqdm


def arg(default, help):
    """A hyperparameter: its default and its line in --help."""
    return field(default=default, metadata={"help": help})


@dataclass
class Args:
    env_id: str = arg("Hopper-v5", "Gymnasium id of the environment (a Box action space)")
    seed: int = arg(1, "seed of the environment, networks, noise and replay sampler")
    total_timesteps: int = arg(1_000_000, "environment steps to train for")
    learning_starts: int = arg(640, "transitions stored before the first update (authors' code)")
    random_steps: int = arg(0, "first steps that act uniformly at random (TD3's warm-up); 0: none")
    buffer_size: int = arg(10_000, "replay buffer capacity (paper: 1e4)")
    batch_size: int = arg(32, "minibatch size")
    gamma: float = arg(0.99, "discount factor")
    tau: float = arg(0.01, "soft target update rate (the paper's eta)")
    actor_lr: float = arg(1e-4, "Adam learning rate of the actor")
    critic_lr: float = arg(1e-3, "Adam learning rate of the critic")
    critic_l2: float = arg(0.01, "L2 penalty: critic_l2 * sum of squared critic parameters")
    hidden_1: int = arg(400, "units of the first hidden layer, in the actor and the critic")
    hidden_2: int = arg(300, "units of the second hidden layer, in the actor and the critic")
    critic_action_layer: int = arg(2, "the critic layer the action enters: 2 (paper), 1 (TD3)")
    output_init: float = arg(3e-3, "the output layers start U(-b, b); torch's b: 1/sqrt(fan_in)")
    ou_theta: float = arg(0.15, "mean reversion of the OU noise; 1: independent Gaussian noise")
    ou_sigma: float = arg(0.2, "scale of the Ornstein-Uhlenbeck noise (half action ranges)")
    eval_every: int = arg(10_000, "environment steps between evaluations")
    eval_episodes: int = arg(10, "episodes of the noise-free policy per evaluation")
    capture_video: bool = arg(False, "record the first episode of every evaluation")
    save_model: bool = arg(False, "save the actor and critic to model.pt at the end")
    cuda: bool = arg(False, "train on the GPU if one is available")
    torch_deterministic: bool = arg(True, "torch.use_deterministic_algorithms: same seed, same run")
    threads: int = arg(1, "torch CPU threads, at most the CPUs this process may use")
    runs_dir: str = arg("runs", "folder that receives the run folder")


def bad_input(message):
    """One line on stderr and exit code 2, the convention of argparse."""
    print(f"{os.path.basename(sys.argv[0])}: error: {message}", file=sys.stderr)
    sys.exit(2)


def note(message):
    """One line on stderr for a run that goes on: a setting that is allowed but easy to miss."""
    print(f"{os.path.basename(sys.argv[0])}: note: {message}", file=sys.stderr)


def cpus():
    """How many CPUs this process may run on."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()


class ArgumentParser(argparse.ArgumentParser):
    def error(self, message):  # argparse would print the whole usage first
        bad_input(message)


def parse_args(argv=None) -> Args:
    parser = ArgumentParser(
        description=" ".join(__doc__.split("\n\n")[0].split()),  # the first paragraph
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    for f in dataclasses.fields(Args):
        flag = "--" + f.name.replace("_", "-")
        if f.type is bool:
            action = argparse.BooleanOptionalAction
            parser.add_argument(flag, action=action, default=f.default, help=f.metadata["help"])
        else:
            parser.add_argument(flag, type=f.type, default=f.default, help=f.metadata["help"])
    args = Args(**vars(parser.parse_args(argv)))
    checks = [
        (0 <= args.seed < 2**64, "--seed must lie in [0, 2^64)"),
        (args.total_timesteps >= 1, "--total-timesteps must be >= 1"),
        (args.batch_size >= 1, "--batch-size must be >= 1"),
        (args.buffer_size >= args.batch_size, "--buffer-size must be >= --batch-size"),
        (args.buffer_size < 2**63, "--buffer-size must be < 2^63 (int64 indices)"),
        (args.learning_starts >= args.batch_size, "--learning-starts must be >= --batch-size"),
        (args.random_steps >= 0, "--random-steps must be >= 0"),
        (0 <= args.gamma <= 1, "--gamma must lie in [0, 1]"),
        (0 < args.tau <= 1, "--tau must lie in (0, 1]"),
        (
            0 < args.actor_lr < math.inf and 0 < args.critic_lr < math.inf,
            "learning rates must be finite and > 0",
        ),
        (0 <= args.critic_l2 < math.inf, "--critic-l2 must be finite and >= 0"),
        (args.hidden_1 >= 1 and args.hidden_2 >= 1, "--hidden-1 and --hidden-2 must be >= 1"),
        (args.critic_action_layer in (1, 2), "--critic-action-layer must be 1 or 2"),
        (0 < args.output_init < math.inf, "--output-init must be finite and > 0"),
        (
            0 < args.ou_theta <= 1 and 0 <= args.ou_sigma < math.inf,
            "--ou-theta must lie in (0, 1], --ou-sigma be finite and >= 0",
        ),
        (args.eval_every >= 1 and args.eval_episodes >= 1, "evaluation settings must be >= 1"),
        (
            1 <= args.threads <= cpus(),
            f"--threads must lie in [1, {cpus()}], the CPUs this process may use",
        ),
    ]
    for ok, message in checks:
        if not ok:  # every comparison is false for NaN; a bound of math.inf refuses inf
            bad_input(message)
    return args


def make_env(env_id, seed, video_folder=None, video_every=1):
    """A seeded environment; with video_folder, every video_every-th episode is recorded."""
    # Only a recorded environment is asked for frames: some environments take no render_mode.
    env = gym.make(env_id, **({"render_mode": "rgb_array"} if video_folder else {}))
    env.reset(seed=seed)  # seeds the episodes to come; later resets continue its generator
    if video_folder:
        trigger = lambda episode: episode % video_every == 0  # noqa: E731
        env = gym.wrappers.RecordVideo(env, video_folder, episode_trigger=trigger)
    env.action_space.seed(seed)
    return env


def check_env(args):
    """Exit with one line unless DDPG can run on --env-id: made as the run makes it, reset and
    stepped once, with the shapes its spaces declare. Returns the observation and action sizes."""
    name = f"--env-id {args.env_id}"
    try:  # an environment is someone else's code: any error it raises is one line
        with warnings.catch_warnings(action="ignore"):  # and no warnings of gymnasium's
            env = gym.make(
                args.env_id, **({"render_mode": "rgb_array"} if args.capture_video else {})
            )
    except Exception as error:
        bad_input(f"{name}: {first_line(error)}")
    action_space, observation_space = env.action_space, env.observation_space
    if not isinstance(action_space, gym.spaces.Box) or len(action_space.shape) != 1:
        bad_input(f"{name}: DDPG needs a 1-D Box action space, got {action_space}")
    if action_space.shape[0] == 0:
        bad_input(f"{name}: the action space is empty")
    if not np.all(np.isfinite(action_space.low) & np.isfinite(action_space.high)):
        bad_input(f"{name}: the action space must be bounded, got {action_space}")
    if not isinstance(observation_space, gym.spaces.Box) or len(observation_space.shape) != 1:
        bad_input(f"{name}: needs a 1-D Box observation space")
    try:
        with warnings.catch_warnings(action="ignore"):  # the checks below say it in one line
            observations = [env.reset(seed=args.seed)[0]]
            observations.append(env.step((action_space.low + action_space.high) / 2)[0])
            if args.capture_video and np.ndim(env.render()) != 3:
                bad_input(f"{name}: render() gives no image to record (--capture-video)")
    except Exception as error:
        bad_input(f"{name}: {first_line(error)}")
    finally:
        env.close()
    for when, obs in zip(["reset", "step"], observations):
        if np.shape(obs) != observation_space.shape:
            bad_input(
                f"{name}: {when} gives observations of shape {np.shape(obs)}, "
                f"its observation space {observation_space.shape}"
            )
    return observation_space.shape[0], action_space.shape[0]


def first_line(error):
    """An exception as one line: its type and the first line of its message."""
    message = str(error).strip().splitlines()
    return f"{type(error).__name__}: {message[0]}" if message else type(error).__name__


def check_memory(args, obs_dim, action_dim):
    """Exit with one line unless the replay buffer and the networks fit in this machine's memory."""
    # A slot: the transition in float32, two int64 counters, at most five float64 of priorities.
    slot = 4 * (2 * obs_dim + action_dim + 2) + 8 * 2 + 8 * 5
    layers = [(obs_dim + action_dim, args.hidden_1), (args.hidden_1 + action_dim, args.hidden_2)]
    layers += [(args.hidden_2, action_dim + 1)]
    # Two networks, each at most these layers; a float32 parameter is held five times: online,
    # target, gradient and Adam's two moments.
    weights = 2 * sum((fan_in + 1) * fan_out for fan_in, fan_out in layers)
    needed = args.buffer_size * slot + 5 * 4 * weights
    memory = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    if needed > memory:
        bad_input(
            f"--buffer-size and --hidden-1/--hidden-2 need {needed / 2**30:.3g} GiB, more "
            f"than the {memory / 2**30:.3g} GiB of this machine"
        )


class OUNoise:
    """Ornstein-Uhlenbeck process x <- x - theta x dt + sigma sqrt(dt) N(0, 1), with dt = 1.

    Its steps are correlated (lag-1 autocorrelation 1 - theta), which explores better than
    independent noise in physical control. Stationary variance: sigma^2 / (theta (2 - theta)).
    """

    def __init__(self, size, theta=0.15, sigma=0.2, rng=None):
        self.size, self.theta, self.sigma = size, theta, sigma
        self.rng = rng if rng is not None else np.random.default_rng()
        self.reset()

    def reset(self):
        self.state = np.zeros(self.size)

    def sample(self):
        self.state = (
            self.state - self.theta * self.state + self.sigma * self.rng.normal(size=self.size)
        )
        return self.state


def init_uniform_(layer, bound):
    nn.init.uniform_(layer.weight, -bound, bound)
    nn.init.uniform_(layer.bias, -bound, bound)


def init_hidden_(layer):
    """U(+-1/sqrt(fan_in)) for hidden layers, as in Lillicrap et al. (2016)."""
    init_uniform_(layer, 1 / np.sqrt(layer.weight.shape[1]))


class Actor(nn.Module):
    def __init__(self, obs_dim, action_low, action_high, hidden=(400, 300), output_init=3e-3):
        super().__init__()
        action_low = torch.as_tensor(action_low, dtype=torch.float32)
        action_high = torch.as_tensor(action_high, dtype=torch.float32)
        self.fc1 = nn.Linear(obs_dim, hidden[0])
        self.fc2 = nn.Linear(hidden[0], hidden[1])
        self.fc_mu = nn.Linear(hidden[1], action_low.numel())
        init_hidden_(self.fc1)
        init_hidden_(self.fc2)
        init_uniform_(self.fc_mu, output_init)  # small, so the first actions sit near the middle
        # tanh gives [-1, 1]; scale and shift it onto any Box, asymmetric bounds included.
        self.register_buffer("action_scale", (action_high - action_low) / 2)
        self.register_buffer("action_bias", (action_high + action_low) / 2)

    def forward(self, obs):
        x = F.relu(self.fc1(obs))
        x = F.relu(self.fc2(x))
        return torch.tanh(self.fc_mu(x)) * self.action_scale + self.action_bias


class QNetwork(nn.Module):
    def __init__(self, obs_dim, action_dim, hidden=(400, 300), action_layer=2, output_init=3e-3):
        super().__init__()
        # The action enters at the second layer (Lillicrap et al.), or beside the observation
        # at the first (action_layer 1: TD3, Tianshou).
        self.action_layer = action_layer
        action_in = [action_dim if action_layer == layer else 0 for layer in (1, 2)]
        self.fc1 = nn.Linear(obs_dim + action_in[0], hidden[0])
        self.fc2 = nn.Linear(hidden[0] + action_in[1], hidden[1])
        self.fc_q = nn.Linear(hidden[1], 1)
        init_hidden_(self.fc1)
        init_hidden_(self.fc2)
        init_uniform_(self.fc_q, output_init)

    def forward(self, obs, action):
        if self.action_layer == 1:
            obs = torch.cat([obs, action], dim=1)
        x = F.relu(self.fc1(obs))
        if self.action_layer == 2:
            x = torch.cat([x, action], dim=1)
        x = F.relu(self.fc2(x))
        return self.fc_q(x).squeeze(1)


class Batch(NamedTuple):
    observations: torch.Tensor
    actions: torch.Tensor
    rewards: torch.Tensor
    next_observations: torch.Tensor
    terminations: torch.Tensor


class ReplayBuffer:
    """A circular buffer of transitions: the newest overwrites the oldest."""

    def __init__(self, buffer_size, obs_dim, action_dim, device="cpu", seed=0):
        self.buffer_size, self.device = buffer_size, device
        self.observations = np.zeros((buffer_size, obs_dim), dtype=np.float32)
        self.actions = np.zeros((buffer_size, action_dim), dtype=np.float32)
        self.rewards = np.zeros(buffer_size, dtype=np.float32)
        self.next_observations = np.zeros((buffer_size, obs_dim), dtype=np.float32)
        self.terminations = np.zeros(buffer_size, dtype=np.float32)
        self.pos, self.full = 0, False
        self.rng = np.random.default_rng(seed)
        # Replay diagnostics: when each slot was written, how often its transition was replayed,
        # and the replay counts of the transitions already overwritten ({replays: transitions}).
        self.stored_at = np.zeros(buffer_size, dtype=np.int64)
        self.replays = np.zeros(buffer_size, dtype=np.int64)
        self.evicted, self.n_added = Counter(), 0

    def __len__(self):
        return self.buffer_size if self.full else self.pos

    def add(self, obs, action, reward, next_obs, terminated):
        self.observations[self.pos] = obs
        self.actions[self.pos] = action
        self.rewards[self.pos] = reward
        self.next_observations[self.pos] = next_obs
        self.terminations[self.pos] = terminated
        if self.full:  # the oldest transition leaves: keep how often it was replayed
            self.evicted[int(self.replays[self.pos])] += 1
        self.replays[self.pos], self.stored_at[self.pos] = 0, self.n_added
        self.n_added += 1
        self.pos = (self.pos + 1) % self.buffer_size
        self.full = self.full or self.pos == 0

    def sample(self, batch_size):
        """Uniformly, with replacement: the batch and the slots it came from."""
        indices = self.rng.integers(0, len(self), size=batch_size)
        return self._batch(indices), indices

    def ages(self, indices):
        """How many transitions were stored after each of these: its age in environment steps."""
        return self.n_added - 1 - self.stored_at[indices]

    def replay_counts(self):
        """{k: how many transitions were replayed exactly k times}, the overwritten ones too."""
        counts = self.evicted + Counter(self.replays[: len(self)].tolist())
        return dict(sorted(counts.items()))

    def _batch(self, indices):
        np.add.at(self.replays, indices, 1)  # not replays[indices] += 1: that counts repeats once
        arrays = (
            self.observations,
            self.actions,
            self.rewards,
            self.next_observations,
            self.terminations,
        )
        return Batch(*(torch.as_tensor(a[indices], device=self.device) for a in arrays))


def evaluate(actor, env, episodes, device):
    """Returns of the deterministic policy (no exploration noise)."""
    returns = []
    for _ in range(episodes):
        obs, _ = env.reset()
        episode_return, done = 0.0, False
        while not done:
            with torch.no_grad():
                action = actor(torch.as_tensor(obs, dtype=torch.float32, device=device))
            obs, reward, terminated, truncated, _ = env.step(action.cpu().numpy())
            episode_return += float(reward)
            done = terminated or truncated
        returns.append(episode_return)
    return np.array(returns)


def eval_row(step, returns):
    """The row of eval.csv for the returns of one evaluation."""
    return {
        "global_step": step,
        "eval_return_mean": returns.mean(),
        "eval_return_std": returns.std(),
        "eval_return_min": returns.min(),
        "eval_return_max": returns.max(),
    }


class CsvLog:
    """A CSV file that gets one whole row at a time: each row is appended and the file closed, so
    a killed run keeps its log. A row that cannot be written (a full disk) ends the run."""

    def __init__(self, path, fields):
        self.path, self.fields, self.size = path, fields, 0
        self.write(dict(zip(fields, fields)))  # the header: each column's name

    def write(self, row):
        try:
            with open(self.path, "a", newline="") as f:
                csv.DictWriter(f, self.fields, lineterminator="\n").writerow(row)
                self.size = f.tell()
        except OSError as error:
            with contextlib.suppress(OSError):
                os.truncate(self.path, self.size)  # no half row stays behind
            run_failed(f"cannot write {self.path}: {error.strerror}", os.path.dirname(self.path))


def make_run_dir(args):
    """Make the run folder, runs_dir/{env_id}__{script}__{seed}__{unix time}, and its config.json.
    A run that finds its name taken (started in the same second) takes the next second. Exit with
    one line, leaving no run folder behind, if it cannot be written."""
    exp_name = os.path.splitext(os.path.basename(__file__))[0]
    stamp, made = int(time.time()), False
    try:
        while not made:
            run_dir = os.path.join(
                args.runs_dir, f"{args.env_id}__{exp_name}__{args.seed}__{stamp}"
            )
            os.makedirs(os.path.dirname(run_dir), exist_ok=True)
            try:
                os.mkdir(run_dir)  # atomic: of two runs that try one name, one gets it
                made = True
            except FileExistsError:
                stamp += 1
        with open(os.path.join(run_dir, "config.json"), "w") as f:
            json.dump(config(args), f, indent=2)
    except OSError as error:
        if made:
            shutil.rmtree(run_dir, ignore_errors=True)
        is_file = os.path.exists(args.runs_dir) and not os.path.isdir(args.runs_dir)
        bad_input(f"--runs-dir {args.runs_dir}: " + ("not a folder" if is_file else error.strerror))
    return run_dir


def config(args):
    """Every flag of the run, for config.json. A runs_dir inside the repository is written
    relative to it, so that a committed run names no machine."""
    values = dataclasses.asdict(args)
    repository = os.path.dirname(os.path.abspath(__file__))
    runs_dir = os.path.abspath(args.runs_dir)
    if os.path.commonpath([repository, runs_dir]) == repository:
        values["runs_dir"] = os.path.relpath(runs_dir, repository)
    return values


def stop_on_signals(run_dir):
    """From now on Ctrl-C (SIGINT) and SIGTERM end the program at once, with one line on stderr."""

    def stop(signum, frame):
        what = "interrupted" if signum == signal.SIGINT else "terminated"
        tqdm.write(f"{what}; the logs so far are in {run_dir}", file=sys.stderr)
        sys.stderr.flush()
        # Not sys.exit: the code running at this moment could catch its exception (numba's
        # compiler does). The logs lose nothing: they are written row by row.
        os._exit(128 + signum)  # 130 for Ctrl-C, 143 for SIGTERM, as the shell reports them

    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, stop)


def run_failed(message, run_dir):
    """One line on stderr and exit code 1: the run cannot go on. Its logs so far stay whole."""
    tqdm.write(f"{message}; the logs so far are in {run_dir}", file=sys.stderr)
    sys.exit(1)


def stop_non_finite(run_dir, step, **values):
    """End the run at the first of values that holds a NaN or an infinity (the loop tests their
    sum, cheaply; this names the culprit)."""
    for name, value in values.items():
        value = value.numpy(force=True) if torch.is_tensor(value) else np.asarray(value)
        if not np.isfinite(value).all():
            run_failed(f"{name} is {value[~np.isfinite(value)].flat[0]} at step {step}", run_dir)
    run_failed(f"{', '.join(values)}: too large to add up at step {step}", run_dir)


if __name__ == "__main__":
    args = parse_args()
    obs_dim, action_dim = check_env(args)
    check_memory(args, obs_dim, action_dim)
    run_dir = make_run_dir(args)  # everything above checks the run before this writes anything
    if args.learning_starts > args.total_timesteps:  # allowed (a quick trial), but not silently
        note("--learning-starts > --total-timesteps: this run makes no update")
    stop_on_signals(run_dir)

    torch.manual_seed(args.seed)
    torch.use_deterministic_algorithms(args.torch_deterministic)
    torch.set_num_threads(args.threads)
    torch.set_flush_denormal(True)  # faster; process-wide (benchmarks/README.md#what-made-it-fast)
    if args.cuda and args.torch_deterministic:  # deterministic cuBLAS needs it before CUDA starts
        os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")
    device = torch.device("cuda" if args.cuda and torch.cuda.is_available() else "cpu")

    env = make_env(args.env_id, args.seed)
    video_folder = os.path.join(run_dir, "videos") if args.capture_video else None
    eval_env = make_env(args.env_id, args.seed + 1, video_folder, args.eval_episodes)
    action_low, action_high = env.action_space.low, env.action_space.high

    hidden, output_init = (args.hidden_1, args.hidden_2), args.output_init
    actor = Actor(obs_dim, action_low, action_high, hidden, output_init).to(device)
    qf = QNetwork(obs_dim, action_dim, hidden, args.critic_action_layer, output_init).to(device)
    actor_target, qf_target = copy.deepcopy(actor), copy.deepcopy(qf)
    actor_params = list(actor.parameters())
    online_params = actor_params + list(qf.parameters())
    target_params = list(actor_target.parameters()) + list(qf_target.parameters())
    actor_optimizer = torch.optim.Adam(actor_params, lr=args.actor_lr, fused=True)
    # d/dtheta of critic_l2 * sum(theta^2) is 2 critic_l2 theta: exactly Adam's weight_decay term.
    qf_optimizer = torch.optim.Adam(
        qf.parameters(), lr=args.critic_lr, weight_decay=2 * args.critic_l2, fused=True
    )
    # Independent streams for the replay sampler and the exploration noise, both from --seed.
    replay_seed, noise_seed = np.random.SeedSequence(args.seed).spawn(2)
    rb = ReplayBuffer(args.buffer_size, obs_dim, action_dim, device, seed=replay_seed)
    noise = OUNoise(action_dim, args.ou_theta, args.ou_sigma, np.random.default_rng(noise_seed))
    noise_scale = (action_high - action_low) / 2

    progress_fields = ["global_step", "episodic_return", "episodic_length", "sps"]
    progress_fields += ["qf_loss", "actor_loss", "q_value", "replay_age", "replay_abs_td"]
    progress = CsvLog(os.path.join(run_dir, "progress.csv"), progress_fields)
    eval_fields = ["global_step", "eval_return_mean", "eval_return_std"]
    eval_fields += ["eval_return_min", "eval_return_max"]
    eval_log = CsvLog(os.path.join(run_dir, "eval.csv"), eval_fields)

    obs, _ = env.reset()
    noise.reset()
    episode_return, episode_length = 0.0, 0
    updates = defaultdict(list)  # what each update of this episode logs; a row holds the means
    start_time = time.time()
    bar = tqdm(range(args.total_timesteps), unit="step", mininterval=1.0, dynamic_ncols=True)
    for global_step in bar:
        if global_step < args.random_steps:  # warm-up: uniform over the action box, no OU step
            action = env.action_space.sample()
        else:  # the deterministic policy plus temporally correlated noise, clipped to the bounds
            with torch.no_grad():
                obs_tensor = torch.as_tensor(obs, dtype=torch.float32, device=device)
                action = actor(obs_tensor).cpu().numpy()
            action = np.clip(action + noise_scale * noise.sample(), action_low, action_high)
        if not math.isfinite(obs.sum() + action.sum()):  # false for any NaN or infinity
            stop_non_finite(run_dir, global_step + 1, observation=obs, action=action)
        next_obs, reward, terminated, truncated, _ = env.step(action)
        if not math.isfinite(next_obs.sum() + reward):
            stop_non_finite(run_dir, global_step + 1, observation=next_obs, reward=reward)
        episode_return += float(reward)
        episode_length += 1

        # Store `terminated`, not `truncated`: a time limit is no property of the state, so the
        # target still bootstraps from next_obs, the true final observation of the episode.
        rb.add(obs, action, reward, next_obs, terminated)

        if global_step + 1 >= args.learning_starts:  # global_step + 1 transitions stored so far
            batch, indices = rb.sample(args.batch_size)
            with torch.no_grad():
                next_q = qf_target(batch.next_observations, actor_target(batch.next_observations))
                target_q = batch.rewards + args.gamma * (1.0 - batch.terminations) * next_q
            q = qf(batch.observations, batch.actions)
            td_error = target_q - q
            qf_loss = td_error.pow(2).mean()
            qf_optimizer.zero_grad()
            qf_loss.backward()
            qf_optimizer.step()

            actor_loss = -qf(batch.observations, actor(batch.observations)).mean()
            actor_optimizer.zero_grad()
            actor_loss.backward(inputs=actor_params)  # skips the critic's own gradients
            actor_optimizer.step()

            with torch.no_grad():  # soft target updates: target += tau * (online - target)
                # One call for all tensors: private torch API, faster (benchmarks/README.md).
                torch._foreach_lerp_(target_params, online_params, args.tau)
            if not math.isfinite(qf_loss.item() + actor_loss.item()):  # the device waits here
                losses = {"td_error": td_error, "qf_loss": qf_loss, "actor_loss": actor_loss}
                stop_non_finite(run_dir, global_step + 1, **losses)
            updates["qf_loss"].append(qf_loss.detach())
            updates["actor_loss"].append(actor_loss.detach())
            updates["q_value"].append(q.detach())
            updates["replay_age"].append(torch.from_numpy(rb.ages(indices)))
            updates["replay_abs_td"].append(td_error.detach().abs())

        if terminated or truncated:
            sps = (global_step + 1) / (time.time() - start_time)
            row = {"global_step": global_step + 1, "episodic_return": episode_return}
            row |= {"episodic_length": episode_length, "sps": round(sps, 1)}
            # Means over the episode's updates. float() waits for a tensor: once per episode.
            row |= {key: float(torch.stack(v).double().mean()) for key, v in updates.items()}
            progress.write(row)
            bar.set_postfix(sps=int(sps), episodic_return=f"{episode_return:.1f}", refresh=False)
            updates.clear()
            obs, _ = env.reset()  # the reset observation starts a new transition, never ends one
            noise.reset()
            episode_return, episode_length = 0.0, 0
        else:
            obs = next_obs

        if (global_step + 1) % args.eval_every == 0:
            returns = evaluate(actor, eval_env, args.eval_episodes, device)
            eval_log.write(eval_row(global_step + 1, returns))

    if args.total_timesteps % args.eval_every:
        returns = evaluate(actor, eval_env, args.eval_episodes, device)
        eval_log.write(eval_row(args.total_timesteps, returns))
    counts = CsvLog(os.path.join(run_dir, "replay_counts.csv"), ["replays", "transitions"])
    for replays, transitions in rb.replay_counts().items():
        counts.write({"replays": replays, "transitions": transitions})
    if args.save_model:
        torch.save(
            {"actor": actor.state_dict(), "qf": qf.state_dict()}, os.path.join(run_dir, "model.pt")
        )
    bar.close()
    env.close()
    eval_env.close()
    print(f"run folder: {run_dir}")
