"""The action-conditioned video diffusion (AVD) baseline: a small pixel U-Net that predicts the frame
after an action chunk, and its training. The planner that uses it is ``swmctl.planning.avd``."""
