"""Figures of the experiments (matplotlib, Agg backend)."""
