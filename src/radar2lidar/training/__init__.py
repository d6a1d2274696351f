"""The training loop (joint triplet learning or a DiSCO baseline) and its tuple sampling."""
