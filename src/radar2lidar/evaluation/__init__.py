"""Retrieval, metrics, loop closure and reports (paper Sec. 4)."""
