"""Evaluation: seeded parallel rollouts, per-episode records and LeRobot-style ``eval_info.json``."""
