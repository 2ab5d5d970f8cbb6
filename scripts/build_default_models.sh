#!/usr/bin/env bash
# Rebuild every checkpoint shipped in swmctl/pretrained/ from scratch, with fixed seeds:
# collect -> make-saqa -> train -> measure -> ship (copy into the package with its model card).
#
#   bash scripts/build_default_models.sh [WORK_DIR]     (default WORK_DIR: build/defaults)
#
# Two lanes run side by side, one CPU thread each (LangTable; OGBench). Every step is
# resumable: re-running the script skips finished collections and resumes trainings.
# On 2 CPU cores about 12.5 hours in all. The LangTable lane is the long one: ~70 min world-model
# collection, 60 min world model, 6 x (11 min demonstrations + 45 min policy), 32 + 31 + 15 min
# policy branches, 30 min + 5 x 3,000 steps (about 30-65 min each) of fine-tuning. The stage
# times measured 2026-12-15 are in README "Shipped models"; the seventh stage's (2026-12-22):
# 15 min of branches and 63 min of fine-tuning on one thread beside another job.
# The two OOD-background bases (2026-12-25) add about 3 hours to the OGBench lane: 2 x (14-27 min of
# demonstrations + 70-105 min of policy), which may make it the longer one. The OGBench world
# model's fourth stage (2026-12-25) adds about 20 min: 8 re-renders of 1.5-2 min and 13 min of
# fine-tuning.
set -euo pipefail
HERE=$(cd "$(dirname "$0")" && pwd)
W=$(realpath -m "${1:-build/defaults}")
mkdir -p "$W"
export OMP_NUM_THREADS=1
CFG=$HERE/defaults

langtable_lane() {
  cd "$W"
  # world-model data: expert pushes of the five paper tasks, reach, separate and play, each with
  # 8 counterfactual 16-step branches every 4 (play: 8) steps; random actions without branches
  for t in green_cube_to_blue_moon red_moon_to_green_star red_pentagon_to_blue_moon \
           yellow_pentagon_to_red_moon yellow_star_to_blue_cube; do
    swmctl collect --env langtable --policy expert --task push_$t --seeds 0-39 --branches 8 --branch-every 4 \
        --out lt_br_expert_push_$t
  done
  swmctl collect --env langtable --policy expert --task reach_blue_cube --seeds 0-29 --branches 8 --branch-every 4 \
      --out lt_br_expert_reach_blue_cube
  swmctl collect --env langtable --policy expert --task separate_green_star --seeds 0-29 --branches 8 \
      --branch-every 4 --out lt_br_expert_separate_green_star
  swmctl collect --env langtable --policy play --seeds 0-59 --branches 8 --branch-every 8 --out lt_br_play
  swmctl collect --env langtable --policy random --seeds 0-99 --out lt_random
  [ -f lt_saqa/meta.json ] || swmctl make-saqa lt_br_* lt_random --out lt_saqa --test-seeds 25-29,35-39,50-59,90-99 \
      --no-progress
  swmctl train --saqa lt_saqa --out lt_swm --config "$CFG/swm_langtable.yaml"
  swmctl train --eval-only --model lt_swm --saqa lt_saqa --json > lt_swm_eval.json
  # the OOD block set, never trained on: 50 play episodes with branches, all OOD-test rows
  swmctl collect --env langtable --policy play --ood --seeds 250-299 --branches 8 --branch-every 8 --out lt_ood_br_play
  [ -f lt_saqa_ood/meta.json ] || swmctl make-saqa lt_ood_br_play --out lt_saqa_ood --test-seeds 250-299 --no-progress
  swmctl train --eval-only --model lt_swm --saqa lt_saqa_ood --json > lt_swm_eval_ood.json
  # the base policy of push_red_moon_to_blue_cube: 1,800 expert demonstrations (300 overfit, docs/base-policy.md)
  swmctl collect --env langtable --policy expert --task push_red_moon_to_blue_cube --seeds 0-1799 \
      --out lt_expert_push_red_moon_to_blue_cube
  swmctl train --kind policy --data lt_expert_push_red_moon_to_blue_cube --task push_red_moon_to_blue_cube \
      --out lt_policy_push_red_moon_to_blue_cube --config "$CFG/policy_langtable.yaml"
  # second stage of the world model: branches of base policies' own samples (the candidates a
  # planner compares), from the shipped base and three more 1,800-demo bases, then a 30-minute
  # fine-tune of lt_swm on all of it (best-of-8 + gradient on the push table: 15.2% -> 32.0%)
  for t in green_cube_to_blue_moon red_moon_to_green_star red_pentagon_to_blue_moon; do
    swmctl collect --env langtable --policy expert --task push_$t --seeds 0-1799 --out lt_expert_push_$t
    swmctl train --kind policy --data lt_expert_push_$t --task push_$t --out lt_policy_push_$t \
        --config "$CFG/policy_langtable.yaml"
  done
  for t in red_moon_to_blue_cube green_cube_to_blue_moon red_moon_to_green_star red_pentagon_to_blue_moon; do
    seeds=0-39; [ $t = red_moon_to_blue_cube ] && seeds=0-59
    swmctl collect --env langtable --policy diffusion --policy-run lt_policy_push_$t --task push_$t --seeds $seeds \
        --branches 8 --branch-every 8 --noise-scale 0.003 --out lt_brpol_push_$t
  done
  [ -f lt_saqa_pol/meta.json ] || swmctl make-saqa lt_br_* lt_random lt_brpol_* --out lt_saqa_pol \
      --test-seeds 25-29,35-39,50-59,90-99 --no-progress
  swmctl train --saqa lt_saqa_pol --out lt_swm_ft --config "$CFG/swm_langtable_finetune.yaml" --init-from lt_swm
  # third stage: two more 1,800-demo bases, branches of all five table bases with push_away chunks
  # (the base block pushed away from its partner), then 3,000 more steps from lt_swm_ft
  # (push table 32.0% -> 42.8%, docs/world-model.md "Branches that push away")
  for t in yellow_pentagon_to_red_moon yellow_star_to_blue_cube; do
    swmctl collect --env langtable --policy expert --task push_$t --seeds 0-1799 --out lt_expert_push_$t
    swmctl train --kind policy --data lt_expert_push_$t --task push_$t --out lt_policy_push_$t \
        --config "$CFG/policy_langtable.yaml"
  done
  for t in yellow_pentagon_to_red_moon yellow_star_to_blue_cube green_cube_to_blue_moon red_moon_to_green_star \
           red_pentagon_to_blue_moon; do
    seeds=40-59; case $t in yellow_*) seeds=0-39;; esac
    swmctl collect --env langtable --policy diffusion --policy-run lt_policy_push_$t --task push_$t --seeds $seeds \
        --branches 8 --branch-every 8 --branch-kinds 'policy*4,oracle,push_away*2,oracle_noise' --noise-scale 0.003 \
        --out lt_brpol3_push_$t
  done
  [ -f lt_saqa_pol3/meta.json ] || swmctl make-saqa lt_br_* lt_random lt_brpol_* lt_brpol3_* --out lt_saqa_pol3 \
      --test-seeds 25-29,35-39,50-59,90-99 --no-progress
  swmctl train --saqa lt_saqa_pol3 --out lt_swm_ft2 --config "$CFG/swm_langtable_finetune2.yaml" --init-from lt_swm_ft
  # fourth stage: 3,000 more steps on the same data with the graded ranking loss
  # (push table 48.8% -> 57.2% with the paper's objective, docs/world-model.md "The graded ranking loss")
  swmctl train --saqa lt_saqa_pol3 --out lt_swm_ft3 --config "$CFG/swm_langtable_finetune3.yaml" --init-from lt_swm_ft2
  # fifth stage: 3,000 more steps with the graded loss at weight 2 (push table 57.2% -> 64.0%,
  # docs/world-model.md "The graded loss at weight 2")
  swmctl train --saqa lt_saqa_pol3 --out lt_swm_ft4 --config "$CFG/swm_langtable_finetune4.yaml" --init-from lt_swm_ft3
  # sixth stage: fresh branches of four of the bases (seeds 0-19), the expert push branches and 60
  # play episodes, 3,000 steps with the graded loss at weight 4 (push rows on the multi-step lane's
  # bases 56.0% -> 66.0%, docs/world-model.md "The graded loss at weight 4")
  for t in green_cube_to_blue_moon red_pentagon_to_blue_moon yellow_pentagon_to_red_moon yellow_star_to_blue_cube; do
    swmctl collect --env langtable --policy diffusion --policy-run lt_policy_push_$t --task push_$t --seeds 0-19 \
        --branches 8 --branch-every 8 --branch-kinds 'policy*4,oracle,push_away*2,oracle_noise' --noise-scale 0.003 \
        --out lt_brpol4_push_$t
  done
  swmctl collect --env langtable --policy play --seeds 0-59 --out lt_play
  [ -f lt_saqa_w4/meta.json ] || swmctl make-saqa lt_br_expert_push_* lt_brpol4_push_* lt_play --out lt_saqa_w4 \
      --test-seeds 15-19,35-39,50-59 --no-progress
  swmctl train --saqa lt_saqa_w4 --out lt_swm_ft6 --config "$CFG/swm_langtable_finetune6.yaml" --init-from lt_swm_ft4
  # seventh stage: branches of the shipped base's own samples (seeds 0-39, push_away chunks) with the
  # same expert push branches and play, 3,000 steps of the sixth stage's recipe from lt_swm_ft6
  # (red moon -> blue cube 88 -> 95 of 100 seeds, and 80 -> 87 on a red moon -> green star base none
  # of the models saw; docs/world-model.md "The planner's own states (DAgger)", the control)
  swmctl collect --env langtable --policy diffusion --policy-run lt_policy_push_red_moon_to_blue_cube \
      --task push_red_moon_to_blue_cube --seeds 0-39 --branches 8 --branch-every 8 \
      --branch-kinds 'policy*4,oracle,push_away*2,oracle_noise' --noise-scale 0.003 --out lt_brpol7_push_red_moon_to_blue_cube
  [ -f lt_saqa_w7/meta.json ] || swmctl make-saqa lt_br_expert_push_* lt_brpol7_push_* lt_play --out lt_saqa_w7 \
      --test-seeds 15-19,35-39,50-59 --no-progress
  swmctl train --saqa lt_saqa_w7 --out lt_swm_ft7 --config "$CFG/swm_langtable_finetune6.yaml" --init-from lt_swm_ft6
  swmctl train --eval-only --model lt_swm_ft7 --saqa lt_saqa_w7 --json > lt_swm_ft7_eval.json
  swmctl train --eval-only --model lt_swm_ft7 --saqa lt_saqa_ood --json > lt_swm_ft7_eval_ood.json
  # the AVD baseline (docs/baselines.md "One push row with all four columns"): one push task's
  # demonstrations, play and the expert push branches' trunks
  swmctl train --kind avd --data lt_expert_push_red_moon_to_green_star --data lt_play --data lt_br_expert_push_* \
      --out lt_avd --config "$CFG/avd_langtable.yaml"
}

ogbench_lane() {
  cd "$W"
  swmctl collect --env ogbench --policy expert --task stack_blue_yellow --seeds 0-99 --branches 8 --branch-every 20 \
      --out og_br_expert
  swmctl collect --env ogbench --policy mix --task stack_blue_yellow --seeds 0-99 --branches 8 --branch-every 20 \
      --out og_br_mix
  [ -f og_saqa/meta.json ] || swmctl make-saqa og_br_expert og_br_mix --out og_saqa --test-seeds 90-99 --no-progress
  swmctl train --saqa og_saqa --out og_swm --config "$CFG/swm_ogbench.yaml"
  swmctl train --eval-only --model og_swm --saqa og_saqa --json > og_swm_eval.json
  # the base policy of stack_blue_yellow: 300 expert demonstrations, with the cubes' positions as
  # an auxiliary target (docs/base-policy.md "The OGBench stacking rows")
  # and of stack_blue_green, whose samples the world model's second stage also sees, and of
  # stack_yellow_red (the third stacking row of the table)
  for t in stack_blue_yellow stack_blue_green stack_yellow_red; do
    swmctl collect --env ogbench --policy expert --task $t --seeds 0-299 --out og_expert_$t
    swmctl train --kind policy --data og_expert_$t --task $t --out og_policy_$t --config "$CFG/policy_ogbench.yaml"
  done
  # the bases of the two OOD-background rows (policy_<task>_ood): 300 expert demonstrations in the
  # new background, the same recipe (docs/base-policy.md, thirty-sixth session)
  for t in stack_red_green stack_blue_yellow; do
    swmctl collect --env ogbench --policy expert --task $t --ood --seeds 0-299 --out og_expert_${t}_ood
    swmctl train --kind policy --data og_expert_${t}_ood --task $t --out og_policy_${t}_ood \
        --config "$CFG/policy_ogbench.yaml"
  done
  # the AVD baseline (docs/baselines.md "The OGBench AVD"): the stacking base's demonstrations
  swmctl train --kind avd --data og_expert_stack_blue_yellow --out og_avd --config "$CFG/avd_ogbench.yaml"
  # second stage: branches of the two bases' own samples plus fresh expert / mix branch data, fine-tuned
  # (docs/world-model.md "OGBench: branches of the stacking bases, fine-tuned"; held out: 25-29, 125-129)
  swmctl collect --env ogbench --policy diffusion --policy-run og_policy_stack_blue_yellow --task stack_blue_yellow \
      --seeds 0-29 --branches 8 --branch-every 10 --out og_br_pol_stack_blue_yellow
  swmctl collect --env ogbench --policy diffusion --policy-run og_policy_stack_blue_green --task stack_blue_green \
      --seeds 0-19,25-29 --branches 8 --branch-every 10 --out og_br_pol_stack_blue_green
  swmctl collect --env ogbench --policy expert --task stack_blue_yellow --seeds 100-129 --branches 8 --branch-every 20 \
      --out og_br_expert2
  swmctl collect --env ogbench --policy mix --task stack_blue_yellow --seeds 100-129 --branches 8 --branch-every 20 \
      --out og_br_mix2
  [ -f og_saqa_pol/meta.json ] || swmctl make-saqa og_br_pol_stack_blue_yellow og_br_pol_stack_blue_green og_br_expert2 \
      og_br_mix2 --out og_saqa_pol --test-seeds 25-29,125-129 --no-progress
  swmctl train --saqa og_saqa_pol --out og_swm_ft --config "$CFG/swm_ogbench_finetune.yaml" --init-from og_swm
  swmctl train --eval-only --model og_swm_ft --saqa og_saqa_pol --json > og_swm_ft_eval.json
  # third stage: reach data, part of it driven by the second stage's own MPPI agent (DAgger-style),
  # with stacking anchors (docs/world-model.md "OGBench reach: the planner's own states")
  K="oracle,oracle_noise*2,oracle_rotated,random*2,other_reach*2"
  i=0
  for c in red blue green yellow; do
    lo=$((200 + 20*i)); hi=$((lo + 19)); i=$((i+1))
    swmctl collect --env ogbench --policy noisy --task reach_$c --seeds $lo-$hi --branches 8 --branch-every 10 \
        --branch-kinds "$K" --out og_br_reach_$c
  done
  swmctl collect --env ogbench --policy planner --policy-run og_swm_ft --task reach_red --seeds 300-319 --branches 8 \
      --branch-every 20 --branch-kinds "$K" --out og_br_planner_red
  i=0
  for c in blue green yellow; do
    lo=$((320 + 10*i)); hi=$((lo + 9)); i=$((i+1))
    swmctl collect --env ogbench --policy planner --policy-run og_swm_ft --task reach_$c --seeds $lo-$hi --branches 8 \
        --branch-every 20 --branch-kinds "$K" --out og_br_planner_$c
  done
  swmctl collect --env ogbench --policy diffusion --policy-run og_policy_stack_blue_yellow --task stack_blue_yellow \
      --seeds 0-14 --branches 8 --branch-every 10 --out og_br_pol3
  [ -f og_saqa_reach/meta.json ] || swmctl make-saqa og_br_reach_red og_br_reach_blue og_br_reach_green og_br_reach_yellow \
      og_br_planner_red og_br_planner_blue og_br_planner_green og_br_planner_yellow og_br_expert2 og_br_mix2 og_br_pol3 \
      --out og_saqa_reach --no-progress \
      --test-seeds 12-14,125-129,216-219,236-239,256-259,276-279,316-319,328-329,338-339,348-349
  swmctl train --saqa og_saqa_reach --out og_swm_ft2 --config "$CFG/swm_ogbench_finetune2.yaml" --init-from og_swm_ft
  swmctl train --eval-only --model og_swm_ft2 --saqa og_saqa_reach --json > og_swm_ft2_eval.json
  # fourth stage: the second stage's stacking collections and the third stage's noisy reach, each
  # shown again on random floors, 1,000 steps from the third stage (scripts/random_floor_stacking.sh;
  # docs/world-model.md "OGBench on random floors from the shipped model")
  RF="og_br_pol_stack_blue_yellow og_br_pol_stack_blue_green og_br_expert2 og_br_mix2 og_br_reach_red og_br_reach_blue og_br_reach_green og_br_reach_yellow"
  for c in $RF; do swmctl random-floors $c --out ${c}_rf --no-progress; done
  [ -f og_saqa_rf/meta.json ] || swmctl make-saqa $RF $(for c in $RF; do echo ${c}_rf; done) --out og_saqa_rf \
      --test-seeds 25-29,125-129,216-219,236-239,256-259,276-279 --no-progress
  swmctl train --saqa og_saqa_rf --out og_swm_ft3 --config "$CFG/swm_ogbench_random_floors.yaml" --init-from og_swm_ft2
  swmctl train --eval-only --model og_swm_ft3 --saqa og_saqa_rf --json > og_swm_ft3_eval.json
}

langtable_lane > "$W/langtable.log" 2>&1 &
lt=$!
ogbench_lane > "$W/ogbench.log" 2>&1 &
og=$!
wait $lt
wait $og

# closed-loop measurements for the model cards (seeds 6000-6049 are never trained on)
cd "$W"
swmctl eval --task reach_blue_cube --model lt_swm_ft7 --planner mppi --seeds 6000-6049 --workers 2 --videos 0 \
    --no-report --no-progress --out eval_lt_reach_blue_cube
swmctl eval --task separate_green_star --model lt_swm_ft7 --planner mppi --seeds 6000-6049 --workers 2 --videos 0 \
    --no-report --no-progress --out eval_lt_separate_green_star
for t in reach_purple_cube separate_green_moon; do
  swmctl eval --task $t --ood --model lt_swm_ft7 --planner mppi --seeds 6000-6049 --workers 2 --videos 0 \
      --no-report --no-progress --out eval_lt_ood_$t
done
swmctl eval --task reach_red --model og_swm_ft3 --planner mppi --seeds 6000-6049 --workers 2 --videos 0 \
    --no-report --no-progress --out eval_og_reach_red
swmctl eval --task stack_blue_yellow --policy og_policy_stack_blue_yellow --model og_swm_ft3 --planner select \
    --proposals 16 --seeds 6000-6049 --workers 2 --videos 0 --no-report --no-progress --out eval_og_policy_swm
swmctl eval --task push_red_moon_to_blue_cube --policy lt_policy_push_red_moon_to_blue_cube --planner none \
    --seeds 6000-6049 --workers 2 --videos 0 --no-report --no-progress --out eval_lt_policy
swmctl eval --task push_red_moon_to_blue_cube --policy lt_policy_push_red_moon_to_blue_cube --model lt_swm_ft7 \
    --seeds 6000-6049 --workers 2 --videos 0 --no-report --no-progress --out eval_lt_policy_swm
swmctl eval --task stack_blue_yellow --policy og_policy_stack_blue_yellow --planner none \
    --seeds 6000-6049 --workers 2 --videos 0 --no-report --no-progress --out eval_og_policy
swmctl eval --task stack_blue_green --policy og_policy_stack_blue_green --planner none \
    --seeds 6000-6049 --workers 2 --videos 0 --no-report --no-progress --out eval_og_policy_stack_blue_green
swmctl eval --task stack_yellow_red --policy og_policy_stack_yellow_red --planner none \
    --seeds 6000-6049 --workers 2 --videos 0 --no-report --no-progress --out eval_og_policy_stack_yellow_red
for t in stack_red_green stack_blue_yellow; do
  swmctl eval --task $t --ood --policy og_policy_${t}_ood --planner none \
      --seeds 6000-6049 --workers 2 --videos 0 --no-report --no-progress --out eval_og_policy_${t}_ood
done

SHIP="python $HERE/ship_checkpoint.py"
$SHIP lt_swm_ft7/best swm_langtable --eval-only lt_swm_ft7_eval.json --eval-only lt_swm_ft7_eval_ood.json \
    --eval eval_lt_reach_blue_cube --eval eval_lt_separate_green_star \
    --eval eval_lt_ood_reach_purple_cube --eval eval_lt_ood_separate_green_moon --eval eval_lt_policy_swm \
    --note "data: scripts/build_default_models.sh (LangTable lane), seeds 0-99, plus branches of five base policies' samples (seeds 0-59 / 0-39, then with push_away seeds 0-39 / 40-59), then branches of four bases' samples (seeds 0-19) with the expert push branches and play, then branches of the shipped base's samples (seeds 0-39) with the same; held out: seeds 25-29,35-39,50-59,90-99 (the last two stages: 15-19,35-39,50-59)" \
    --note "training: scripts/defaults/swm_langtable.yaml, 60 minutes on one CPU thread, then scripts/defaults/swm_langtable_finetune.yaml (--init-from), 30 minutes, then scripts/defaults/swm_langtable_finetune2.yaml, 3,000 steps, then scripts/defaults/swm_langtable_finetune3.yaml (graded ranking loss), 3,000 steps, then scripts/defaults/swm_langtable_finetune4.yaml (graded loss at weight 2), 3,000 steps, then scripts/defaults/swm_langtable_finetune6.yaml (graded loss at weight 4, on branches of four bases), 3,000 steps, then the same recipe on branches of the shipped base, 3,000 steps"
$SHIP og_swm_ft3/best swm_ogbench --eval-only og_swm_ft3_eval.json --eval eval_og_reach_red --eval eval_og_policy_swm \
    --note "data: 100 expert stack_blue_yellow + 100 mix episodes with branches, seeds 0-99 (held out 90-99); then branches of the stack_blue_yellow / stack_blue_green bases' samples (seeds 0-29 / 0-19,25-29) and 30 + 30 expert / mix episodes with branches (seeds 100-129); held out: 25-29, 125-129; then 80 noisy reach episodes of the four cubes (seeds 200-279) and 50 reach episodes driven by the second stage's MPPI agent (seeds 300-349), both with reach-heavy branches, 15 base-policy episodes (seeds 0-14) and the expert / mix anchors; held out: 12-14, 125-129 and the last seeds of each reach block; then the second stage's stacking collections and the 80 noisy reach episodes again, each shown on the default floor and re-rendered on random floors (held out 25-29, 125-129, 216-219, 236-239, 256-259, 276-279)" \
    --note "training: scripts/defaults/swm_ogbench.yaml, 45 minutes on one CPU thread, then scripts/defaults/swm_ogbench_finetune.yaml (--init-from), 30 minutes, then scripts/defaults/swm_ogbench_finetune2.yaml (--init-from), 30 minutes (2,000 steps beside three other jobs), then scripts/defaults/swm_ogbench_random_floors.yaml (--init-from), 1,000 steps in 13 minutes"
$SHIP lt_policy_push_red_moon_to_blue_cube/best policy_push_red_moon_to_blue_cube --eval eval_lt_policy \
    --note "data: 1,800 expert demonstrations (seeds 0-1799); training: scripts/defaults/policy_langtable.yaml, 45 minutes"
$SHIP og_policy_stack_blue_yellow/best policy_stack_blue_yellow --eval eval_og_policy \
    --note "data: 300 expert demonstrations (seeds 0-299); training: scripts/defaults/policy_ogbench.yaml, 12,000 steps (83 minutes on one thread beside two other jobs)"
$SHIP og_policy_stack_blue_green/best policy_stack_blue_green --eval eval_og_policy_stack_blue_green \
    --note "data: 300 expert demonstrations (seeds 0-299); training: scripts/defaults/policy_ogbench.yaml, 12,000 steps"
$SHIP og_policy_stack_yellow_red/best policy_stack_yellow_red --eval eval_og_policy_stack_yellow_red \
    --note "data: 300 expert demonstrations (seeds 0-299); training: scripts/defaults/policy_ogbench.yaml, 12,000 steps"
for t in stack_red_green stack_blue_yellow; do
  $SHIP og_policy_${t}_ood/best policy_${t}_ood --eval eval_og_policy_${t}_ood \
      --note "data: 300 expert demonstrations in the OOD background (seeds 0-299, --ood); training: scripts/defaults/policy_ogbench.yaml, 12,000 steps"
done
$SHIP lt_avd/last avd_langtable \
    --note "data: 1,800 expert push_red_moon_to_green_star demonstrations (seeds 0-1799), 60 play episodes and the expert push branches' trunks (seeds 0-39); training: scripts/defaults/avd_langtable.yaml, 4,030 steps"
$SHIP og_avd/last avd_ogbench \
    --note "data: 300 expert stack_blue_yellow demonstrations (seeds 0-299, 8 held out); training: scripts/defaults/avd_ogbench.yaml, 45 minutes on one thread"
du -sh "$HERE/../swmctl/pretrained"
