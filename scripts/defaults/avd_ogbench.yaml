# The OGBench AVD of the policy-improvement table (nineteenth session): the LangTable AVD's recipe
# (half the default channels, 2 DDIM steps, the residual target with v-prediction) at OGBench's
# 56x56. 45 minutes of one thread (docs/baselines.md has what it predicts).
max_minutes: 45
batch_size: 16
lr: 0.0003
eval_every: 500
val_episodes: 8
psnr_pairs: 16
threads: 1
model:
  channels: [16, 16, 32]
  num_inference_steps: 2
