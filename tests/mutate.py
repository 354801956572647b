"""Mutation check of the test suite: one-line errors in the algorithm that some test must catch.

    python tests/mutate.py                 # every mutant, in a scratch copy of the repository
    python tests/mutate.py --only 3 17     # some of them

Each mutant is a one-line change to the scripts, made where a student or a careless edit would make
it. A change to the lines the three scripts share is made in all three, as a real edit would be
(otherwise the fence test alone would catch it). For each mutant the fast tests of the scripts run
(test_formulas, test_buffers, the in-process parts of test_scripts) and the first failing test is
printed: a mutant that no test fails SURVIVES. First the unmutated copy must pass them all, so that
a kill is the mutant's doing. Known equivalent mutants (the change cannot alter any result) are
listed with the reason, and a survivor among them is expected. Runs in a scratch copy, so the
working tree is never changed.
"""

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
ALL = ("ddpg_uniform.py", "ddpg_per_proportional.py", "ddpg_per_rank.py")
PER = ("ddpg_per_proportional.py", "ddpg_per_rank.py")
RANK, PROPORTIONAL, UNIFORM = (
    ("ddpg_per_rank.py",),
    ("ddpg_per_proportional.py",),
    ("ddpg_uniform.py",),
)

# (files, old text, new text, what it breaks); old must occur once in each file.
MUTANTS = [
    # the critic's target
    (ALL, "batch.rewards + args.gamma * (1.0 - batch.terminations) * next_q", "batch.rewards + args.gamma * next_q", "target: no termination mask"),
    (ALL, "batch.rewards + args.gamma * (1.0 - batch.terminations) * next_q", "batch.rewards + (1.0 - batch.terminations) * next_q", "target: no discount"),
    (ALL, "batch.rewards + args.gamma * (1.0 - batch.terminations) * next_q", "args.gamma * (1.0 - batch.terminations) * next_q", "target: no reward"),
    (ALL, "batch.rewards + args.gamma * (1.0 - batch.terminations) * next_q", "batch.rewards + args.gamma * batch.terminations * next_q", "target: mask inverted"),
    (ALL, "qf_target(batch.next_observations, actor_target(batch.next_observations))", "qf_target(batch.next_observations, actor(batch.next_observations))", "target: online actor"),
    (ALL, "qf_target(batch.next_observations, actor_target(batch.next_observations))", "qf(batch.next_observations, actor_target(batch.next_observations))", "target: online critic"),
    (ALL, "qf_target(batch.next_observations, actor_target(batch.next_observations))", "qf_target(batch.observations, actor_target(batch.next_observations))", "target: Q' at s, not s'"),
    (ALL, "qf_target(batch.next_observations, actor_target(batch.next_observations))", "qf_target(batch.next_observations, batch.actions)", "target: stored action, not mu'(s')"),
    # the critic's loss and optimizer
    (ALL, "td_error = target_q - q", "td_error = q - target_q", "TD error sign"),
    (UNIFORM, "qf_loss = td_error.pow(2).mean()", "qf_loss = td_error.abs().mean()", "critic loss: L1"),
    (UNIFORM, "qf_loss = td_error.pow(2).mean()", "qf_loss = td_error.pow(2).sum()", "critic loss: sum, not mean"),
    (ALL, "weight_decay=2 * args.critic_l2", "weight_decay=args.critic_l2", "L2: half the gradient"),
    (ALL, "qf.parameters(), lr=args.critic_lr", "qf.parameters(), lr=args.actor_lr", "critic learning rate"),
    # the actor
    (ALL, "actor_loss = -qf(batch.observations, actor(batch.observations)).mean()", "actor_loss = qf(batch.observations, actor(batch.observations)).mean()", "actor loss sign"),
    (ALL, "actor_loss = -qf(batch.observations, actor(batch.observations)).mean()", "actor_loss = -qf_target(batch.observations, actor(batch.observations)).mean()", "actor loss: target critic"),
    (ALL, "actor_loss = -qf(batch.observations, actor(batch.observations)).mean()", "actor_loss = -qf(batch.next_observations, actor(batch.next_observations)).mean()", "actor loss at s'"),
    (ALL, "torch.optim.Adam(actor_params, lr=args.actor_lr", "torch.optim.Adam(actor_params, lr=args.critic_lr", "actor learning rate"),
    # the networks
    (ALL, "init_uniform_(self.fc_q, output_init)", "init_uniform_(self.fc_q, 3e-3)", "critic output init ignores --output-init"),
    (ALL, "init_uniform_(self.fc_mu, output_init)", "init_hidden_(self.fc_mu)", "actor output init as a hidden layer's"),
    (ALL, "        if self.action_layer == 1:\n            obs = torch.cat", "        if self.action_layer == 2:\n            obs = torch.cat", "critic: the action at the input for layer 2"),
    (ALL, "hidden, args.critic_action_layer, output_init", "hidden, 2, output_init", "--critic-action-layer ignored"),
    (ALL, "self.fc2 = nn.Linear(hidden[0], hidden[1])", "self.fc2 = nn.Linear(hidden[0], 300)", "actor: --hidden-2 ignored"),
    # soft updates
    (ALL, "torch._foreach_lerp_(target_params, online_params, args.tau)", "torch._foreach_lerp_(target_params, online_params, 1 - args.tau)", "soft update toward 1 - tau"),
    (ALL, "torch._foreach_lerp_(target_params, online_params, args.tau)", "torch._foreach_lerp_(online_params, target_params, args.tau)", "soft update of the online nets"),
    # exploration
    (ALL, "self.state - self.theta * self.state + self.sigma", "self.state + self.theta * self.state + self.sigma", "OU: mean reversion sign"),
    (ALL, "self.state - self.theta * self.state + self.sigma", "self.state - self.theta * self.state + self.theta", "OU: theta for sigma"),
    (ALL, "noise_scale = (action_high - action_low) / 2", "noise_scale = action_high - action_low", "noise scale: full range"),
    (ALL, "noise_scale = (action_high - action_low) / 2", "noise_scale = (action_high + action_low) / 2", "noise scale: the centre"),
    (ALL, "action = np.clip(action + noise_scale * noise.sample(), action_low, action_high)", "action = np.clip(action + noise_scale * noise.sample(), -1, 1)", "clip to [-1, 1], not the bounds"),
    (ALL, "action = np.clip(action + noise_scale * noise.sample(), action_low, action_high)", "action = action + noise_scale * noise.sample()", "no clipping"),
    (ALL, "            noise.reset()\n            episode_return, episode_length = 0.0, 0\n", "            episode_return, episode_length = 0.0, 0\n", "noise never reset"),
    (ALL, "replay_seed, noise_seed = np.random.SeedSequence(args.seed).spawn(2)", "replay_seed = noise_seed = args.seed", "one stream for noise and replay"),
    # storing
    (ALL, "rb.add(obs, action, reward, next_obs, terminated)", "rb.add(obs, action, reward, next_obs, terminated or truncated)", "truncation stored as terminal"),
    (ALL, "rb.add(obs, action, reward, next_obs, terminated)", "rb.add(next_obs, action, reward, next_obs, terminated)", "stores next_obs as obs"),
    (ALL, "if global_step + 1 >= args.learning_starts:", "if global_step + 1 > args.learning_starts:", "learning starts a step late"),
    (ALL, "torch.use_deterministic_algorithms(args.torch_deterministic)", "torch.use_deterministic_algorithms(False)", "--torch-deterministic ignored"),
    # evaluation and logs
    (ALL, "action = actor(torch.as_tensor(obs, dtype=torch.float32, device=device))\n            obs, reward", "action = actor(torch.as_tensor(obs, dtype=torch.float32, device=device)) + 0.1\n            obs, reward", "evaluation not noise-free"),
    (ALL, "if (global_step + 1) % args.eval_every == 0:", "if global_step % args.eval_every == 0:", "evaluation a step early"),
    (ALL, "float(torch.stack(v).double().mean())", "float(v[-1].double().mean())", "log: the latest update, not the episode's mean"),
    (ALL, "            updates.clear()\n", "", "log: means never reset"),
    (ALL, 'updates["replay_abs_td"].append(td_error.detach().abs())', 'updates["replay_abs_td"].append(td_error.detach())', "replayed |TD error| without abs"),
    (ALL, "return self.n_added - 1 - self.stored_at[indices]", "return self.n_added - self.stored_at[indices]", "age off by one"),
    (ALL, "np.add.at(self.replays, indices, 1)", "self.replays[indices] += 1", "replay counts miss repeats"),
    (ALL, "self.replays[self.pos], self.stored_at[self.pos] = 0, self.n_added", "self.stored_at[self.pos] = self.n_added", "replay count not reset on overwrite"),
    (ALL, "        if self.full:  # the oldest", "        if True:  # the oldest", "empty slots counted as evicted"),
    # PER: beta, weights, priorities
    (PER, "beta = args.beta0 + (1.0 - args.beta0) * global_step / args.total_timesteps", "beta = args.beta0", "beta not annealed"),
    (PER, "beta = args.beta0 + (1.0 - args.beta0) * global_step / args.total_timesteps", "beta = args.beta0 + (1.0 - args.beta0) * (global_step + 1) / args.total_timesteps", "beta schedule a step ahead"),
    (PER, "weights = (len(self) * probabilities) ** -beta", "weights = (len(self) * probabilities) ** beta", "weights: exponent sign"),
    (PER, "weights = (len(self) * probabilities) ** -beta", "weights = probabilities**-beta", "weights without N (EQUIVALENT: N cancels in the normalisation)"),
    (PER, "weights /= weights.max()", "weights /= weights.sum()", "weights normalised by the sum"),
    (PER, "weights /= weights.max()", "weights /= weights.min()", "weights normalised by the minimum"),
    (PER, "qf_loss = (weights * td_error.pow(2)).mean()", "qf_loss = td_error.pow(2).mean()", "critic loss unweighted"),
    (PER, "qf_loss = (weights * td_error.pow(2)).mean()", "qf_loss = (weights * td_error).pow(2).mean()", "weights squared in the loss"),
    (PER, "rb.update_priorities(indices, td_error.detach())", "rb.update_priorities(indices, weights * td_error.detach())", "priority: weighted TD error"),
    (PER, "self.max_priority = max(self.max_priority, *priorities.tolist())", "self.max_priority = max(priorities.tolist())", "max priority: the batch's, not running"),
    (PER, "self.max_priority = max(self.max_priority, *priorities.tolist())", "self.max_priority = self.max_priority", "max priority never updated"),
    (PER, 'row |= {"beta": beta, "max_priority": rb.max_priority}', 'row |= {"beta": args.beta0, "max_priority": rb.max_priority}', "log: beta0 for beta"),
    (PER, 'row["ess"] = float((w.sum(1).pow(2) / w.pow(2).sum(1)).mean())', 'row["ess"] = float((w.sum(1) / w.pow(2).sum(1)).mean())', "ESS formula"),
    (RANK, "self.priorities.update(self.pos, self.max_priority)", "self.priorities.update(self.pos, 1.0)", "rank: new transitions at 1, not the max"),
    (RANK, "self.max_priority = 1.0  #", "self.max_priority = 2.0  #", "rank: running max starts at 2"),
    (RANK, "priorities = np.abs(torch.as_tensor(td_errors).numpy(force=True))", "priorities = torch.as_tensor(td_errors).numpy(force=True)", "rank: signed TD error"),
    (RANK, "indices, probabilities = self.priorities.sample(batch_size, self.rng)", "indices, probabilities = self.priorities.sample(batch_size, np.random.default_rng(0))", "rank: sampler ignores its generator"),
    (PROPORTIONAL, "priorities = np.abs(td_errors) + self.eps", "priorities = np.abs(td_errors)", "proportional: no eps"),
    (PROPORTIONAL, "self.priorities.update(indices, priorities**self.alpha)", "self.priorities.update(indices, priorities)", "proportional: no alpha"),
    (PROPORTIONAL, "self.priorities.update(self.pos, self.max_priority**self.alpha)", "self.priorities.update(self.pos, self.max_priority)", "proportional: new priority without alpha"),
    (PROPORTIONAL, "td_errors = torch.as_tensor(td_errors).numpy(force=True).astype(np.float64)", "td_errors = torch.as_tensor(td_errors).numpy(force=True)", "proportional: float32 priorities"),
    (PROPORTIONAL, "probabilities = self.priorities[indices] / self.priorities.total", "probabilities = self.priorities[indices] / len(self)", "proportional: P not normalised by the total (EQUIVALENT: the total cancels in the normalisation)"),
    (PROPORTIONAL, "no_overflow = (np.log(f64.max) - np.log(args.buffer_size)) /", "no_overflow = np.log(f64.max) /", "alpha bound ignores the buffer size"),
    (PROPORTIONAL, "no_underflow = np.log(f64.tiny) / np.log(args.eps) if args.eps < 1 else np.inf", "no_underflow = np.inf", "alpha bound ignores underflow"),
    (RANK, "and args.alpha * np.log(args.buffer_size) <= -np.log(np.finfo(np.float64).tiny)", "and args.alpha <= -np.log(np.finfo(np.float64).tiny)", "rank alpha bound ignores the buffer size"),
]  # fmt: skip


def scratch_copy():
    """The tracked and untracked (not ignored) files of the repository, in a temporary folder."""
    target = Path(tempfile.mkdtemp(prefix="mutants-"))
    listed = subprocess.run(
        ["git", "ls-files", "--cached", "--others", "--exclude-standard"],
        cwd=REPO, capture_output=True, text=True, check=True,
    ).stdout.split()  # fmt: skip
    for name in listed:
        if (REPO / name).is_file():
            (target / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(REPO / name, target / name)
    return target


def kill_suite(files):
    """The fast tests of the mutated scripts: test_formulas for those scripts, all of
    test_buffers, and test_scripts but for its end-to-end runs (minutes, and covered above)."""
    stems = " or ".join(Path(f).stem for f in files)
    fast = "ou or tiny or bad or bound or interface or defaults or networks or action"
    return [
        ["tests/test_formulas.py", "-k", stems],
        ["tests/test_buffers.py"],
        ["tests/test_scripts.py", "-k", fast],
    ]


def first_failure(root, files):
    """The first failing test of the kill suite, or None."""
    env = dict(os.environ, OMP_NUM_THREADS="1", MUJOCO_GL="egl", PYTHONDONTWRITEBYTECODE="1")
    for args in kill_suite(files):
        command = [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", *args]
        proc = subprocess.run(command, cwd=root, env=env, capture_output=True, text=True)
        if proc.returncode not in (0, 5):  # 5: no test selected
            failed = re.findall(r"^(?:FAILED|ERROR) (\S+)", proc.stdout, re.MULTILINE)
            return failed[0] if failed else proc.stdout.strip().splitlines()[-1]
    return None


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", type=int, nargs="*", help="numbers of the mutants to run")
    args = parser.parse_args()
    root = scratch_copy()
    survivors = []
    try:
        broken = first_failure(root, ALL)  # a kill means something only if the copy passes
        if broken:
            sys.exit(f"mutate.py: the unmutated copy fails {broken}; fix that first")
        for n, (files, old, new, what) in enumerate(MUTANTS):
            if args.only and n not in args.only:
                continue
            originals = {f: (root / f).read_text() for f in files}
            for f, text in originals.items():
                if text.count(old) != 1:
                    sys.exit(f"mutant {n} ({what}): its text occurs {text.count(old)} times in {f}")
                (root / f).write_text(text.replace(old, new))
            try:
                killer = first_failure(root, files)
            finally:
                for f, text in originals.items():
                    (root / f).write_text(text)
            verdict = f"killed by {killer}" if killer else "SURVIVED"
            if not killer:
                survivors.append(n)
            print(f"{n:3d} {what}: {verdict}", flush=True)
    finally:
        shutil.rmtree(root)
    print(f"{len(survivors)} survivors: {survivors}")


if __name__ == "__main__":
    main()
