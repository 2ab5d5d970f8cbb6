# The LangTable AVD of the policy-improvement table (sixteenth session): half the default channels
# and 2 DDIM steps cost 0.21x the default per plan (benchmarks/avd_cost.py), so a 50-seed cell fits
# about an hour of one core. The change from the current frame is diffused (target: residual) and
# the network predicts v (prediction_type: v_prediction), both the defaults. 35 minutes of one thread
# alone gave 4,030 steps of 16 pairs; beside another job 35 minutes give about 2,500, so the budget
# is the step count (docs/baselines.md has what it predicts). The shipped avd_langtable: 4,030 steps
# in 55 minutes beside other jobs.
max_steps: 4030
max_minutes: 75
batch_size: 16
lr: 0.0003
eval_every: 500
val_episodes: 8
psnr_pairs: 16
threads: 1
model:
  channels: [16, 16, 32]
  num_inference_steps: 2
