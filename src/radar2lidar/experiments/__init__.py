"""End-to-end experiments that chain every stage: the demo and the paper's protocol."""
