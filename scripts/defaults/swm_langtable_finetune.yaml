# The shipped LangTable world model's second stage (scripts/build_default_models.sh): the first-stage
# model (swm_langtable.yaml) fine-tuned (--init-from) on its data plus branches of four 1,800-demo base
# policies' own samples. Same recipe, lower peak learning rate (docs/world-model.md).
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
hue_augment: 0.5
