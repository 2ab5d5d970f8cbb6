#!/usr/bin/env bash
# The OGBench world model that should see grasps in a new background: fine-tune the shipped model
# on stacking and reach branch data shown twice, on the default floor and on random floors, pick
# the completion threshold on the default floor's held-out expert episodes, then measure the five
# stacking rows (three default-floor, two OOD-background) with the shipped bases, base | SWM.
#
#   bash scripts/random_floor_stacking.sh [WORK_DIR]         (default WORK_DIR: build/random_floors)
#   SMOKE=1 bash scripts/random_floor_stacking.sh /tmp/rf     (every step on 1-2 seeds, short episodes:
#                                                              checks the commands, measures nothing)
#   TRAIN_STEPS=3000 bash scripts/random_floor_stacking.sh    (another fine-tune length; default: the
#                                                              config's 1,000)
#
# Why (docs/world-model.md, "OGBench on random floors"; docs/base-policy.md, thirty-seventh session):
# the shipped model reads a median "grasped" of 0.011 on the expert's red-on-green lifts in the new
# background, so the stacking agent never switches to placing there (SWM 7% against the base's 18%).
# The eighteenth session's random-floor fine-tune lifted those rows to 22% but lost default-floor
# stacking at the spec's 0.9 threshold (its "grasped" seldom passed 0.9 there); at 0.5 the loss was
# inside the noise. This script makes the threshold a measured choice (benchmarks/completion_test.py
# on the default floor only: the new background stays unseen until the closed loop) and adds the
# third stage's noisy reach data of all four cubes, so the fine-tune does not forget reach (with
# red and blue only, reach fell from 197/200 to 190/200). This script (1,000 steps) made
# the swm_ogbench shipped on 2026-12-25 (docs/world-model.md, "OGBench on random floors from the
# shipped model"): about 75 minutes on 2 cores.
#
# Two lanes of one thread. Every step resumes: collections and re-renders skip finished episodes,
# training resumes from last/, the table skips finished cells. Measured on 2 cores (2026-12-25):
# collections with their re-renders about 30 min per lane, training 1,000 steps 13 min, the two
# completion tests 4 min, the table's ten cells 30 min on two lanes.
#
# INIT (default: the shipped swm_ogbench) is the model fine-tuned. The shipped model of 2026-12-25
# was fine-tuned from the one shipped before it, the third stage (og_swm_ft2 of
# scripts/build_default_models.sh, which rebuilds the chain); from the default, a rerun fine-tunes
# the shipped model once more.
set -euo pipefail
HERE=$(cd "$(dirname "$0")" && pwd)
REPO=$(cd "$HERE/.." && pwd)
W=$(realpath -m "${1:-build/random_floors}")
mkdir -p "$W"
export OMP_NUM_THREADS=1 MUJOCO_GL=${MUJOCO_GL:-egl}
PRE=$REPO/swmctl/pretrained
INIT=$(realpath -m "${INIT:-$PRE/swm_ogbench}")
REACH_KINDS="oracle,oracle_noise*2,oracle_rotated,random*2,other_reach*2"

if [ "${SMOKE:-0}" = 1 ]; then
  S_POL_BY=0; S_POL_BG=25; S_ANCHOR=100; S_REACH_R=216; S_REACH_B=236; S_REACH_G=256; S_REACH_Y=276
  TEST=25,100,236
  STEPS="--max-steps 30"; TRAIN="--max-steps 4"; CT="--seeds 9100 --max-steps 40"
  TABLE="--seeds 6000 --eval-max-steps 30"
else
  S_POL_BY=0-29; S_POL_BG=0-19,25-29; S_ANCHOR=100-129; S_REACH_R=200-219; S_REACH_B=220-239
  S_REACH_G=240-259; S_REACH_Y=260-279; TEST=25-29,125-129,216-219,236-239,256-259,276-279
  STEPS=""; TRAIN=${TRAIN_STEPS:+--max-steps $TRAIN_STEPS}; CT="--seeds 9100-9111"; TABLE="--seeds 6000-6049"
fi

# data: the second stage's collections (branches of the two stacking bases' samples, expert and mix
# anchors) and the third stage's noisy reach collections of all four cubes, each then rendered on
# random floors. One lane: BASE_TASK BASE_SEEDS ANCHOR_POLICY, then REACH_CUBE REACH_SEEDS twice
# (outputs named after them)
lane() {
  swmctl collect --env ogbench --policy diffusion --policy-run "$PRE/policy_$1" --task "$1" --seeds "$2" \
      --branches 8 --branch-every 10 $STEPS --no-progress --out "pol_$1"
  swmctl collect --env ogbench --policy "$3" --task stack_blue_yellow --seeds $S_ANCHOR --branches 8 \
      --branch-every 20 $STEPS --no-progress --out "$3"
  for r in "$4:$5" "$6:$7"; do
    swmctl collect --env ogbench --policy noisy --task "reach_${r%%:*}" --seeds "${r#*:}" --branches 8 \
        --branch-every 10 --branch-kinds "$REACH_KINDS" $STEPS --no-progress --out "reach_${r%%:*}"
  done
  for c in "pol_$1" "$3" "reach_$4" "reach_$6"; do swmctl random-floors "$c" --out "${c}_rf" --no-progress; done
}

cd "$W"
lane stack_blue_yellow $S_POL_BY expert red $S_REACH_R green $S_REACH_G > lane_a.log 2>&1 &
a=$!
lane stack_blue_green $S_POL_BG mix blue $S_REACH_B yellow $S_REACH_Y > lane_b.log 2>&1 &
b=$!
wait $a || { echo "lane a failed: $W/lane_a.log" >&2; exit 1; }
wait $b || { echo "lane b failed: $W/lane_b.log" >&2; exit 1; }

# every question once on the default floor and once on a random one; held out by seed
DATA="pol_stack_blue_yellow pol_stack_blue_green expert mix reach_red reach_blue reach_green reach_yellow"
[ -f saqa/meta.json ] || swmctl make-saqa $DATA $(for c in $DATA; do echo ${c}_rf; done) --out saqa \
    --test-seeds $TEST --no-progress
swmctl train --saqa saqa --out swm_rf --init-from "$INIT" \
    --config "$HERE/defaults/swm_ogbench_random_floors.yaml" $TRAIN --no-progress
[ -s swm_rf_eval.json ] || { swmctl train --eval-only --model swm_rf --saqa saqa --json > swm_rf_eval.json.tmp \
    && mv swm_rf_eval.json.tmp swm_rf_eval.json; }

# the completion threshold: the most on-time switches on the default floor's expert episodes
# (held-out seeds 9100-9111); the new background is measured the same way, not chosen on
CTEST="python $REPO/benchmarks/completion_test.py --world ogbench --model swm_rf --thresholds 0.3,0.5,0.7,0.9 $CT --json"
[ -s completion_default.json ] || { $CTEST > completion_default.json.tmp && mv completion_default.json.tmp completion_default.json; }
[ -s completion_ood.json ] || { $CTEST --ood > completion_ood.json.tmp && mv completion_ood.json.tmp completion_ood.json; }
THR=$(python -c "import json; print(json.load(open('completion_default.json'))['all']['best_threshold'])")
echo "completion threshold (default floor): $THR"

# the five stacking rows with the shipped bases, base | SWM (best of 16), two lanes on one root
table() {
  python "$REPO/benchmarks/policy_improvement.py" --root table --rows stack,stack_ood --columns base,swm \
      --stages eval --model-ogbench swm_rf --policy-run shipped --planner select --proposals 16 \
      --done-threshold "$THR" $TABLE --workers 1 --videos 0 --no-progress "$@"
}
table > table_a.log 2>&1 &
a=$!
sleep 5
table > table_b.log 2>&1 || { echo "table lane b failed: $W/table_b.log" >&2; exit 1; }
wait $a || { echo "table lane a failed: $W/table_a.log" >&2; exit 1; }
table > table_final.log 2>&1  # both lanes done: nothing left to run, the table written once more
cat table/table.md
