"""Reinforcement learning: tasks, Gymnasium env and batched VecEnvs, training, manifest."""
