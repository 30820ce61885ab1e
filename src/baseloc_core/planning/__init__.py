"""Planners: multistage dynamic programming (the paper) and a greedy baseline."""
