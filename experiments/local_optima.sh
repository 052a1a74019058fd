#!/usr/bin/env bash
# The local-optima experiment of issue 6 (the paper's figure 2 on this repo's tasks):
# for each locomotion task, vanilla PPO (entropy 0.01), PPO-GAGE (sigma0 = 0.5) and PPO with
# the paper's tuned entropy coefficient (table 2), the same budget and seeds, then the
# summary table and the SVG curves under experiments/results/.
#
#   bash experiments/local_optima.sh            # BUDGET=400000 env steps per run, seeds 1-3
#                                               # (the committed results; ~75 min on 2 cores)
#   BUDGET=1000000 SEEDS="1 2 3 4 5" JOBS=2 bash experiments/local_optima.sh
#
# Runs go to experiments/runs/<task>/<config>/seed<k>/ (not committed); a run that has a
# summary.json is not run again, so an interrupted experiment continues where it stopped.
set -euo pipefail
cd "$(dirname "$0")/.."

BUDGET=${BUDGET:-400000}
SEEDS=${SEEDS:-"1 2 3"}
JOBS=${JOBS:-2}
TASKS=${TASKS:-"ant_beam ant_ball_pole biped_tightrope ant_dribble cheetah_flip"}
CONFIGS=${CONFIGS:-"ppo_entropy ppo_gage ppo_tuned"}
RUNS=${RUNS:-experiments/runs}
OUT=${OUT:-experiments/results}

# Table 2 of the paper (continuous actions), by the paper task each task stands for.
tuned() {
  case "$1" in
    ant_ball_pole) echo 1.39e-2 ;;   # Ant Acrobatics
    ant_dribble) echo 7.2e-4 ;;      # Humanoid Dribbling
    cheetah_flip) echo 1.93e-3 ;;    # Humanoid Cartwheel
    biped_tightrope) echo 5.18e-3 ;; # Humanoid Tightrope
    ant_beam) echo 1e-4 ;;           # Dog Balance Beam
    *) echo "no tuned coefficient for $1" >&2; exit 2 ;;
  esac
}

cargo build --release --quiet
GAGE=target/release/gage

jobs_file=$(mktemp)
trap 'rm -f "$jobs_file"' EXIT
for task in $TASKS; do
  for config in $CONFIGS; do
    case $config in
      ppo_entropy) exploration='{"type": "entropy", "coef": 0.01}' ;;
      ppo_gage) exploration='{"type": "gage", "sigma0": 0.5}' ;;
      ppo_tuned) exploration="{\"type\": \"entropy\", \"coef\": $(tuned "$task")}" ;;
    esac
    for seed in $SEEDS; do
      dir=$RUNS/$task/$config/seed$seed
      [ -f "$dir/summary.json" ] && continue
      mkdir -p "$dir"
      # 32 environments, [128, 128] networks and running observation normalization for
      # every agent (joint velocities reach tens of rad/s; unscaled, they kept the KL
      # above target at the smallest learning rate); everything else is table 4's PPO.
      cat > "$dir/job.json" <<JSON
{
  "task": "$task",
  "total_steps": $BUDGET,
  "seed": $seed,
  "num_envs": 32,
  "exploration": $exploration,
  "ppo": {"actor_hidden": [128, 128], "critic_hidden": [128, 128], "empirical_normalization": true}
}
JSON
      echo "$dir" >> "$jobs_file"
    done
  done
done

echo "$(wc -l < "$jobs_file") runs of $BUDGET env steps, $JOBS at a time"
# One environment thread per run: two runs side by side use two cores better than one
# run on both (its update is single-threaded).
xargs -a "$jobs_file" -P "$JOBS" -I{} sh -c \
  "$GAGE --threads 1 train {}/job.json --out {} --quiet --checkpoint-every 50 > {}/train.log 2>&1 \
     && echo done {} || { echo FAILED {}; cat {}/train.log; exit 255; }"

$GAGE report "$RUNS" --out "$OUT"
cat "$OUT/summary.md"
