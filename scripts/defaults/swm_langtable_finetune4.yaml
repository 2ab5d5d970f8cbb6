# The shipped LangTable world model's fifth stage (scripts/build_default_models.sh): the fourth-stage
# model (swm_langtable_finetune3.yaml) fine-tuned 3,000 more steps on the same data with the graded
# ranking loss at weight 2 (the fourth stage's 1): its graded loss was still falling when that stage
# ended. Push table 57.2% -> 64.0% (docs/world-model.md, "The graded loss at weight 2"). Otherwise
# the fourth stage's recipe; best/ (held-out accuracy and ranking AUC) is shipped.
max_steps: 3000
max_minutes: 240
lr: 0.0003
warmup_steps: 100
eval_every: 500
eval_rows: 2048
rank_weight: 1.0
graded_rank_weight: 2.0
graded_rank_margin: 0.02
branch_group_prob: 0.5
rank_eval_groups: 500
aux_weight: 20.0
threads: 1
hue_augment: 0.5
