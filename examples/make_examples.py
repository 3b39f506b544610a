#!/usr/bin/env python3
"""Writes the example demonstrations in this folder (deterministic).

- fig2.csv: the paper's Fig 2 target sin(2*pi*t) + cos(6*pi*t), 10 s at 1 kHz.
- walking.csv: a synthetic 6-DOF gait (hip, knee, ankle, both legs), 0.9 Hz,
  20 s at 200 Hz, with measurement noise and jittered
  timestamps, shaped like joint-angle recordings of level walking (radians).
- drumming.csv: a 2-DOF beat at 1.2 Hz whose second DOF hits twice per
  period (its 2nd harmonic dominates), 12 s at 500 Hz.
"""
import math
import random
from pathlib import Path

HERE = Path(__file__).resolve().parent


def write(name, header, rows):
    with open(HERE / name, "w") as f:
        f.write(",".join(header) + "\n")
        for r in rows:
            f.write(",".join(f"{v:.6f}" for v in r) + "\n")


def fig2():
    rows = []
    for i in range(10001):
        t = i * 1e-3
        rows.append((t, math.sin(2 * math.pi * t) + math.cos(6 * math.pi * t)))
    write("fig2.csv", ["t", "y"], rows)


def gait(phase):
    """Joint angles (rad) of one leg at gait phase in [0, 1)."""
    w = 2 * math.pi * phase
    hip = 0.35 * math.cos(w) + 0.05 * math.cos(2 * w + 0.4)
    knee = 0.55 + 0.45 * math.cos(2 * w - 0.9) * (0.6 + 0.4 * math.cos(w - 1.2)) + 0.1 * math.sin(w)
    ankle = 0.15 * math.sin(w + 0.6) + 0.1 * math.sin(2 * w + 1.3) - 0.05
    return hip, knee, ankle


def walking():
    rng = random.Random(42)
    f = 0.9
    rows = []
    t = 0.0
    while t < 20.0:
        left = gait((f * t) % 1.0)
        right = gait((f * t + 0.5) % 1.0)
        drift = 0.0
        vals = [v + drift + rng.gauss(0.0, 0.01) for v in left + right]
        rows.append((t, *vals))
        t += 0.005 + rng.uniform(-0.0005, 0.0005)
    write("walking.csv", ["t", "l_hip", "l_knee", "l_ankle", "r_hip", "r_knee", "r_ankle"], rows)


def drumming():
    f = 1.2
    rows = []
    for i in range(6001):
        t = i * 2e-3
        w = 2 * math.pi * f * t
        left = 0.6 * math.sin(w) + 0.1 * math.sin(3 * w)
        right = 0.2 * math.sin(w + 0.5) + 0.5 * math.sin(2 * w) ** 3
        rows.append((t, left, right))
    write("drumming.csv", ["t", "l_elbow", "r_elbow"], rows)


if __name__ == "__main__":
    fig2()
    walking()
    drumming()
