"""Training: learning-rate schedule, checkpoints with exact resume, the training loop and its loss curves."""
