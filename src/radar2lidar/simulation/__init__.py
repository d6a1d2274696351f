"""Multi-session radar and lidar simulation written in the real datasets' layouts
(`simulation.api.simulate`). Nothing is imported here: numba loads only when a sensor runs."""
