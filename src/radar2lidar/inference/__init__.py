"""Signatures from trained runs: the inference side of the model."""
