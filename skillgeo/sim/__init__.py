"""Simulation helpers (C MuJoCo reference rollouts)."""
