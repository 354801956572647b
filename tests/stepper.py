"""Run a training script in-process and keep a copy of its state before every step.

The scripts are one flat loop over `tqdm(range(total_timesteps))`. `run_stepwise` swaps tqdm for
an iterator (the grader's own: coursework/runner.py's RecordingBar) that, before handing out each
step, copies what the loop holds at that moment: the networks, the optimizers' state, the replay
buffer (its generator included), the noise process, and the loop variables of the step before
(the batch, the target, the TD error, the weights, ...).
Consecutive snapshots then bracket exactly one step, which a test can redo by hand. The scripts
grow no hooks for this: the test talks to them through their command line, as a user does.
"""

import runpy
import signal
import sys
from pathlib import Path

import pytest
import torch
import tqdm

from coursework.runner import RecordingBar  # the grader's own copy of the loop, step by step


def run_in_process(script_path, argv, cwd, bar=None):
    """Run script_path as `python script_path *argv` in cwd, in this process; return the globals
    it ends with. With `bar`, that class stands in for tqdm. Restores the process-wide torch state
    and the signal handlers the script sets."""
    script_path = str(Path(script_path).resolve())
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(cwd)
        mp.setattr(sys, "argv", [script_path, *argv])
        mp.setenv("OMP_NUM_THREADS", "1")
        if bar is not None:
            mp.setattr(tqdm, "tqdm", bar)
        mp.syspath_prepend(str(Path(script_path).parent))
        threads = torch.get_num_threads()
        handlers = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
        try:
            return runpy.run_path(script_path, run_name="__main__")
        finally:  # later tests need torch's defaults, and pytest its own Ctrl-C
            for signum, handler in handlers.items():
                signal.signal(signum, handler)
            torch.set_num_threads(threads)
            torch.use_deterministic_algorithms(False)
            torch.set_flush_denormal(False)


def run_stepwise(script_path, argv, cwd):
    """run_in_process with a snapshot before every step; returns (snapshots, the run's folder)."""
    result = run_in_process(script_path, argv, cwd, bar=RecordingBar)
    return RecordingBar.last.snapshots, Path(cwd) / result["run_dir"]
