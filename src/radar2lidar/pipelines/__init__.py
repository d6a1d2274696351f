"""What chains stages and writes a results folder: evaluate, sweeps, demo, benchmarks."""
