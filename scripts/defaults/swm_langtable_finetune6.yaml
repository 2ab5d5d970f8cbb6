# The shipped LangTable world model's sixth stage (scripts/build_default_models.sh): the fifth-stage
# model (swm_langtable_finetune4.yaml) fine-tuned 3,000 more steps with the graded ranking loss at
# weight 4 (the fifth stage's 2), on fresh branches of four 1,800-demo bases (seeds 0-19), the
# expert push branches and play episodes. Push rows on those bases 112/200 -> 132/200 (exact
# McNemar p = 0.02), MPPI on the OOD block set 45 -> 46/50 and 44 -> 46/50 (docs/world-model.md,
# "The graded loss at weight 4"). Otherwise the fifth stage's recipe; best/ is shipped.
max_steps: 3000
max_minutes: 240
lr: 0.0003
warmup_steps: 100
eval_every: 500
eval_rows: 2048
rank_weight: 1.0
graded_rank_weight: 4.0
graded_rank_margin: 0.02
branch_group_prob: 0.5
rank_eval_groups: 500
aux_weight: 20.0
threads: 1
hue_augment: 0.5
