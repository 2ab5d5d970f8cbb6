# The shipped LangTable world model's fourth stage (scripts/build_default_models.sh): the third-stage
# model (swm_langtable_finetune2.yaml) fine-tuned again (--init-from) on the same data with the graded
# ranking loss: pairs of branches of one start and question with the SAME answer, ordered by how far
# their true outcome lies towards "yes" (docs/world-model.md, "The graded ranking loss"). Otherwise the
# third stage's recipe, fixed at 3,000 steps; best/ (held-out accuracy and ranking AUC) is shipped.
max_steps: 3000
max_minutes: 240
lr: 0.0003
warmup_steps: 100
eval_every: 500
eval_rows: 2048
rank_weight: 1.0
graded_rank_weight: 1.0
graded_rank_margin: 0.02
branch_group_prob: 0.5
rank_eval_groups: 500
aux_weight: 20.0
threads: 1
hue_augment: 0.5
