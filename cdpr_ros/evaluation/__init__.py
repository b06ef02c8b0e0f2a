"""Evaluation: the paper's protocols, experiments behind results/, PID tuning, reporting."""
