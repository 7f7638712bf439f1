"""Simulation-side benchmarks behind ``dexcraft bench``: figures are whole-run medians, never CI assertions."""

from __future__ import annotations

import os
import platform
import statistics
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import torch

from dexcraft_pb.robots.grasp_check import add_fixed_cylinder, close_hand_action
from dexcraft_pb.robots.keypoints import arm_hand_keypoints, leap_hand_keypoints, shadow_keypoints
from dexcraft_pb.robots.xarm6_leap import XArm6Leap
from dexcraft_pb.sim.client import PhysicsConfig, make_client


def machine_info() -> dict[str, Any]:
    return {
        "cpu": platform.processor() or platform.machine(),
        "cores": os.cpu_count(),
        "torch_threads": torch.get_num_threads(),
        "python": platform.python_version(),
        "torch": torch.__version__,
    }


def median_ms(fn: Callable[[], object], repeats: int, warmup: int = 2) -> float:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append((time.perf_counter() - start) * 1e3)
    return statistics.median(times)


def _control_steps_per_s(robot: XArm6Leap, action_fn: Callable[[], np.ndarray], steps: int,
                         substeps: int) -> float:
    start = time.perf_counter()
    for _ in range(steps):
        robot.step(action_fn(), substeps)
    return steps / (time.perf_counter() - start)


def bench_robot(batch: int = 1000, repeats: int = 20, control_steps: int = 100, seed: int = 0) -> dict[str, Any]:
    """FK time for ``batch`` configurations (16 keypoints) and PyBullet speed of the arm + hand.

    ``steps_per_s_*`` are physics steps per second (dt 1/240); ``control_steps_per_s_*`` are 20 Hz control
    steps (12 physics steps each) per second, holding still in free space and closing on a fixed cylinder.
    """
    rng = np.random.default_rng(seed)
    out: dict[str, Any] = {"batch": batch}
    for name, model in (("leap", leap_hand_keypoints()), ("arm_leap", arm_hand_keypoints()),
                        ("shadow", shadow_keypoints())):
        q = torch.as_tensor(rng.uniform(-0.3, 1.0, size=(batch, model.n_joints)), dtype=torch.float32)
        with torch.no_grad():
            out[f"fk_{name}_ms"] = round(median_ms(lambda m=model, x=q: m(x), repeats), 3)
    out["fk_batch_ms"] = out["fk_leap_ms"]
    physics = PhysicsConfig()
    client = make_client(config=physics)
    robot = XArm6Leap(client)
    zero = np.zeros(22)
    hold = _control_steps_per_s(robot, lambda: zero, control_steps, physics.substeps)
    client.disconnect()
    client = make_client(config=physics)
    robot = XArm6Leap(client)
    add_fixed_cylinder(client)
    grasp = _control_steps_per_s(robot, lambda: close_hand_action(robot), control_steps, physics.substeps)
    client.disconnect()
    out.update({
        "control_steps_per_s_hold": round(hold, 1),
        "control_steps_per_s_grasp": round(grasp, 1),
        "steps_per_s_hold": round(hold * physics.substeps, 1),
        "steps_per_s_grasp": round(grasp * physics.substeps, 1),
        "machine": machine_info(),
    })
    return out


def bench_env(task: str, obs_mode: str = "state", steps: int = 100, repeats: int = 3, seed: int = 0) -> dict[str, Any]:
    """Control steps per second of one task under seeded random actions, on the current thread.

    Each repeat resets the task and runs ``steps`` control steps; the figures are medians over repeats.
    ``steps_per_s`` divides by wall-clock time; ``cpu_steps_per_s`` by this process's CPU time
    (``time.process_time``), which other work on a shared machine disturbs much less.
    """
    from dexcraft_pb.registration import make

    rates, cpu_rates = [], []
    rng = np.random.default_rng(seed)
    with make(task, obs_mode=obs_mode, max_episode_steps=10**6) as env:
        for r in range(repeats):
            env.reset(seed=seed + r)
            start, cpu_start = time.perf_counter(), time.process_time()
            for _ in range(steps):
                env.step(rng.uniform(-0.02, 0.02, size=22))
            cpu = time.process_time() - cpu_start
            rates.append(steps / (time.perf_counter() - start))
            cpu_rates.append(steps / max(cpu, 1e-9))
    steps_per_s = statistics.median(rates)
    return {"task": task, "obs_mode": obs_mode, "steps": steps, "repeats": repeats,
            "steps_per_s": round(steps_per_s, 1), "cpu_steps_per_s": round(statistics.median(cpu_rates), 1),
            "real_time_factor": round(steps_per_s / 20.0, 2), "machine": machine_info()}
