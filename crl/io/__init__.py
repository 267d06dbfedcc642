"""File formats below both training and inference (model files)."""
