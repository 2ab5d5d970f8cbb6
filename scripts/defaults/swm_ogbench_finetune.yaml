# The OGBench world model fine-tuned (--init-from swmctl/pretrained/swm_ogbench) on branches of the
# stacking base policies' own samples (collect --env ogbench --policy diffusion) plus fresh expert
# and mix branch data of the first stage's kind, so that the states and chunks the planner compares
# are in the data (docs/world-model.md). The first stage's recipe with a lower peak learning rate.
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
