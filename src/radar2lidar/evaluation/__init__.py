"""Array-level evaluation, testable without a model: nearest-neighbour search, retrieval per
method, recall, precision-recall and loop closure (paper Sec. 4)."""
