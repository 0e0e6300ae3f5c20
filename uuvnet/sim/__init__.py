"""Simulation: the world that owns truth, deployment, the wiring of a run, its checks
(Theorem 1, BFS against networkx) and its results."""
