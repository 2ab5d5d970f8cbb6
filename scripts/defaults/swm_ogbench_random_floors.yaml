# An OGBench model fine-tuned (--init-from; the shipped swm_ogbench is this from the third stage) on
# stacking and reach branch data shown twice, on the default floor and again on random floors (swmctl
# random-floors), so that "grasped" and "on cube" keep their answers in a background the model never
# saw. The second stage's recipe (swm_ogbench_finetune.yaml) with a step budget instead of minutes:
# the eighteenth session's try kept step 1,000 of 3,000 (docs/world-model.md, "OGBench on random
# floors"), and 1,000 steps made the shipped swm_ogbench (2026-12-25). Used by
# scripts/random_floor_stacking.sh and the fourth stage of scripts/build_default_models.sh.
max_steps: 1000
max_minutes: 240
lr: 0.0003
warmup_steps: 100
eval_every: 500
eval_rows: 2048
rank_weight: 1.0
branch_group_prob: 0.5
rank_eval_groups: 500
aux_weight: 20.0
threads: 1
