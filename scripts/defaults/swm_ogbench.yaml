# The shipped OGBench world model (scripts/build_default_models.sh).
max_minutes: 45
eval_every: 500
eval_rows: 2048
rank_weight: 1.0
branch_group_prob: 0.5
rank_eval_groups: 500
aux_weight: 20.0
threads: 1
