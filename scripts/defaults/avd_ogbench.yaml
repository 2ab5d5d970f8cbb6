# The OGBench AVD of the policy-improvement table: the LangTable AVD's recipe (half the default
# channels, 2 DDIM steps, the residual target with v-prediction) at OGBench's 56x56, with the
# residual amplified 8x. OGBench frames change little in 16 actions (the residual's RMS is 0.025
# against LangTable's 0.06), and without the gain the model's error floor (27.7 dB held out) stayed
# far below copying the current frame (docs/baselines.md). 45 minutes of one thread.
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
  residual_gain: 8
