# The LangTable AVD of the policy-improvement table (sixteenth session): half the default channels
# and 2 DDIM steps cost 0.21x the default per plan (benchmarks/avd_cost.py), so a 50-seed cell fits
# about an hour of one core. The change from the current frame is diffused (target: residual) and
# the network predicts v (prediction_type: v_prediction), both the defaults. 35 minutes of one thread:
# about 4,000 steps of 16 pairs (docs/baselines.md has what it predicts).
max_minutes: 35
batch_size: 16
lr: 0.0003
eval_every: 500
val_episodes: 8
psnr_pairs: 16
threads: 1
model:
  channels: [16, 16, 32]
  num_inference_steps: 2
