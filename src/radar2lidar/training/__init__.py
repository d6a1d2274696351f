"""Triplet sampling, the training loop and signature extraction."""
