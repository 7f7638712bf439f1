"""Data for learning: batch keys, demo windows through torchrl replay buffers, normalizers, augmentation."""
