"""Synthetic data with known truth: trajectories and rendered sequences."""
