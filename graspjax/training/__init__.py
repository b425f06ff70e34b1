"""What every trainer shares: checkpoints (and the training loop)."""
