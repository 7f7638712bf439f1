"""Training: one loop for every policy (progress bar, EMA, atomic checkpoints, exact resume, loss curves)."""
