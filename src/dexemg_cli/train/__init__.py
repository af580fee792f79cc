"""Training: datasets from labelled sessions, the training loop, baselines, DDP, dataset import."""
