"""Simulation plumbing: one PyBullet client per env, poses, URDF writing."""
