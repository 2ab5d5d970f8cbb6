# The shipped OGBench model fine-tuned (--init-from swmctl/pretrained/swm_ogbench) on stacking and
# reach branch data shown twice, on the default floor and again on random floors (swmctl
# random-floors), so that "grasped" and "on cube" keep their answers in a background the model never
# saw. The second stage's recipe (swm_ogbench_finetune.yaml) with a step budget instead of minutes:
# the eighteenth session's try kept step 1,000 of 3,000 (docs/world-model.md, "OGBench on random
# floors"). Used by scripts/random_floor_stacking.sh and the fourth stage of
# scripts/build_default_models.sh, both with --max-steps 1000: the shipped swm_ogbench (2026-12-25)
# is 1,000 steps of this from the third-stage model.
max_steps: 3000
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
