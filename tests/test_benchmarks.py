"""The benchmarks' own logic, on runs too short to time anything: what they report, not how fast."""

import json
import os
import subprocess
import sys

import pytest

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.mark.parametrize("script", ["ddpg_uniform", "ddpg_per_rank"])
def test_step_sections_finds_the_scripts_calls(script):
    # 240 steps after learning starts: the first 200 updates are left out, 40 are timed.
    command = [sys.executable, "-m", "benchmarks.step_sections", "--child", script]
    env = os.environ | {"OMP_NUM_THREADS": "1", "MUJOCO_GL": "egl"}
    proc = subprocess.run(
        command + ["--steps", "240"], cwd=REPO, env=env, capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stderr
    found = json.loads(proc.stdout.splitlines()[-1])
    timed = ["add", "sample", "ages", "env.step", "backward", "Adam.step"]
    assert all(found[section] > 0 for section in timed), found  # each wrapper saw its calls
    # PER's priority update is found in its script and only there.
    assert (found["update_priorities"] > 0) == (script == "ddpg_per_rank"), found
    parts = sum(value for section, value in found.items() if section != "step")
    assert found["rest"] > 0 and parts == pytest.approx(found["step"]), found


def test_step_sections_refuses_too_few_steps():
    command = [sys.executable, "-m", "benchmarks.step_sections", "--steps", "200"]
    proc = subprocess.run(command, cwd=REPO, capture_output=True, text=True)
    assert proc.returncode == 2 and proc.stdout == ""
    assert (
        proc.stderr == "benchmarks.step_sections: error: --rounds must be >= 1 and --steps > 200\n"
    )
