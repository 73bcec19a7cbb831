"""VQ-VAE motion tokenizer: SMPL motions <-> discrete token ids (4 frames per token)."""
