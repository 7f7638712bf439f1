"""Demonstrations: dataset folders, sub-goal labels, expert collection and replay (MimicGen, teleop next)."""
