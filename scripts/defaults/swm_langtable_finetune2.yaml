# The shipped LangTable world model's third stage (scripts/build_default_models.sh): the second-stage
# model (swm_langtable_finetune.yaml) fine-tuned again (--init-from) on all its data plus policy
# branches with push_away chunks from two more bases and new seeds of three (docs/world-model.md,
# "Branches that push away"). Same recipe, fixed at 3,000 steps; best/ (held-out accuracy) is shipped.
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
hue_augment: 0.5
