"""Solvers: linear stability, multiple scales, harmonic balance, time domain, shooting."""
