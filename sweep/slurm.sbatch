#!/bin/bash
# One sweep run per Slurm array task: task i runs line i of a commands file.
#
#   python -m sweep --preset paper --commit --print-commands > sweep/commands.txt
#   sbatch --array=1-$(wc -l < sweep/commands.txt)%20 sweep/slurm.sbatch sweep/commands.txt
#
# Each line is the sweep runner for one run, so a task whose run is done already exits at once,
# and submitting the same array again resumes the sweep (once the earlier array has ended).
# Add --partition, --time or an environment's activation to suit your cluster.
#SBATCH --job-name=ddpg-sweep
#SBATCH --cpus-per-task=1
#SBATCH --mem=4G
#SBATCH --time=12:00:00
#SBATCH --output=slurm-%A_%a.out
set -euo pipefail
commands=${1:?usage: sbatch --array=1-N sweep/slurm.sbatch COMMANDS_FILE}
line=$(sed -n "${SLURM_ARRAY_TASK_ID}p" "$commands")
[[ -n $line ]] || { echo "no line $SLURM_ARRAY_TASK_ID in $commands" >&2; exit 2; }
echo "$line"
eval "$line"
