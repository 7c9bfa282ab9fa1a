"""Baseline controllers the paper compares against: SIMBICON with CMA-ES-optimised parameters."""
