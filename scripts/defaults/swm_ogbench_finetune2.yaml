# The OGBench model's third stage (--init-from the second, scripts/defaults/swm_ogbench_finetune.yaml):
# the second stage's recipe on reach data. Noisy reach experts of all four cubes and the second
# stage's own MPPI agent driving reach episodes (collect --policy planner, DAgger-style), both with
# reach-heavy branches, plus stacking anchors of the second stage's kind. docs/world-model.md,
# "OGBench reach: the planner's own states". 2,000 steps in 30 minutes of one thread beside three
# other jobs.
max_minutes: 30
lr: 0.0003
warmup_steps: 100
eval_every: 500
eval_rows: 2048
rank_weight: 1.0
branch_group_prob: 0.5
rank_eval_groups: 500
aux_weight: 20.0
threads: 1
