#!/usr/bin/env python3
"""Writes sim/assets/motion_humanoid.urdf: the default simulated humanoid.

Our own model (Apache-2.0, like the rest of the repository), built from
simple shapes so that a physics step stays cheap at 1 kHz: a pelvis root
(fixed in the simulator), legs with 6 joints each, a 3-joint waist and arms
with 7 joints each: 29 revolute joints. Lengths in metres, masses in kg,
inertias of solid boxes/cylinders about their centre, limits in rad, rad/s
and N*m. Z is up (the URDF convention). Run it again after editing; the
simulator tests check the joint count and names.
"""
import pathlib

OUT = pathlib.Path(__file__).resolve().parent.parent / "sim" / "assets" / "motion_humanoid.urdf"

parts = []


def box_inertia(m, x, y, z):
    return (m * (y * y + z * z) / 12, m * (x * x + z * z) / 12, m * (x * x + y * y) / 12)


def cyl_inertia(m, r, length):
    side = m * (3 * r * r + length * length) / 12
    return (side, side, m * r * r / 2)


def link(name, mass, inertia, geometry=None, origin=(0, 0, 0)):
    ixx, iyy, izz = inertia
    o = " ".join(f"{v:g}" for v in origin)
    geo = ""
    if geometry is not None:
        geo = (f'    <visual><origin xyz="{o}"/><geometry>{geometry}</geometry></visual>\n'
               f'    <collision><origin xyz="{o}"/><geometry>{geometry}</geometry></collision>\n')
    parts.append(
        f'  <link name="{name}">\n'
        f'    <inertial><origin xyz="{o}"/><mass value="{mass:g}"/>'
        f'<inertia ixx="{ixx:.6g}" ixy="0" ixz="0" iyy="{iyy:.6g}" iyz="0" izz="{izz:.6g}"/></inertial>\n'
        f'{geo}  </link>')


def joint(name, parent, child, xyz, axis, lower, upper, effort, velocity=10.0):
    parts.append(
        f'  <joint name="{name}" type="revolute">\n'
        f'    <parent link="{parent}"/><child link="{child}"/>\n'
        f'    <origin xyz="{" ".join(f"{v:g}" for v in xyz)}" rpy="0 0 0"/>\n'
        f'    <axis xyz="{" ".join(str(v) for v in axis)}"/>\n'
        f'    <limit lower="{lower}" upper="{upper}" effort="{effort}" velocity="{velocity}"/>\n'
        f'  </joint>')


def small(name):
    # A short connecting link between two joints of a multi-axis hip,
    # shoulder or wrist (a real mass keeps the multibody well conditioned).
    link(name, 0.3, (4e-4, 4e-4, 4e-4), '<sphere radius="0.03"/>')


X, Y, Z = (1, 0, 0), (0, 1, 0), (0, 0, 1)

link("pelvis", 8.0, box_inertia(8.0, 0.2, 0.3, 0.15), '<box size="0.2 0.3 0.15"/>')

# Legs: hip yaw -> roll -> pitch, knee, ankle pitch -> roll.
for side, s in (("l", 1), ("r", -1)):
    joint(f"{side}_hip_yaw", "pelvis", f"{side}_hip_yaw_link", (0, s * 0.1, -0.1), Z, -0.8, 0.8, 150)
    small(f"{side}_hip_yaw_link")
    joint(f"{side}_hip_roll", f"{side}_hip_yaw_link", f"{side}_hip_roll_link", (0, 0, 0), X, -0.8, 0.8, 150)
    small(f"{side}_hip_roll_link")
    joint(f"{side}_hip_pitch", f"{side}_hip_roll_link", f"{side}_thigh", (0, 0, 0), Y, -2.0, 1.5, 200)
    link(f"{side}_thigh", 6.0, cyl_inertia(6.0, 0.06, 0.4), '<cylinder radius="0.06" length="0.36"/>', (0, 0, -0.2))
    joint(f"{side}_knee", f"{side}_thigh", f"{side}_shank", (0, 0, -0.4), Y, -0.1, 2.4, 200)
    link(f"{side}_shank", 3.5, cyl_inertia(3.5, 0.05, 0.4), '<cylinder radius="0.05" length="0.36"/>', (0, 0, -0.2))
    joint(f"{side}_ankle_pitch", f"{side}_shank", f"{side}_ankle_link", (0, 0, -0.4), Y, -0.9, 0.7, 100)
    small(f"{side}_ankle_link")
    joint(f"{side}_ankle_roll", f"{side}_ankle_link", f"{side}_foot", (0, 0, 0), X, -0.5, 0.5, 60)
    link(f"{side}_foot", 1.0, box_inertia(1.0, 0.22, 0.1, 0.05), '<box size="0.22 0.1 0.05"/>', (0.04, 0, -0.05))

# Waist: yaw -> roll -> pitch onto the torso.
joint("waist_yaw", "pelvis", "waist_yaw_link", (0, 0, 0.1), Z, -1.0, 1.0, 150)
small("waist_yaw_link")
joint("waist_roll", "waist_yaw_link", "waist_roll_link", (0, 0, 0), X, -1.0, 1.0, 150)
small("waist_roll_link")
joint("waist_pitch", "waist_roll_link", "torso", (0, 0, 0), Y, -1.0, 1.0, 150)
link("torso", 15.0, box_inertia(15.0, 0.2, 0.34, 0.4), '<box size="0.2 0.34 0.4"/>', (0, 0, 0.22))
parts.append('  <joint name="neck" type="fixed"><parent link="torso"/><child link="head"/>'
             '<origin xyz="0 0 0.52" rpy="0 0 0"/></joint>')
link("head", 3.0, (0.015, 0.015, 0.015), '<sphere radius="0.1"/>')

# Arms: shoulder pitch -> roll -> yaw, elbow, wrist yaw -> pitch -> roll.
for side, s in (("l", 1), ("r", -1)):
    joint(f"{side}_shoulder_pitch", "torso", f"{side}_shoulder_pitch_link", (0, s * 0.22, 0.38), Y, -3.0, 3.0, 150)
    small(f"{side}_shoulder_pitch_link")
    joint(f"{side}_shoulder_roll", f"{side}_shoulder_pitch_link", f"{side}_shoulder_roll_link", (0, 0, 0), X,
          -1.5 if s > 0 else -3.0, 3.0 if s > 0 else 1.5, 150)
    small(f"{side}_shoulder_roll_link")
    joint(f"{side}_shoulder_yaw", f"{side}_shoulder_roll_link", f"{side}_upper_arm", (0, 0, 0), Z, -2.5, 2.5, 100)
    link(f"{side}_upper_arm", 2.0, cyl_inertia(2.0, 0.04, 0.28), '<cylinder radius="0.04" length="0.26"/>', (0, 0, -0.14))
    joint(f"{side}_elbow", f"{side}_upper_arm", f"{side}_forearm", (0, 0, -0.28), Y, -0.1, 2.6, 100)
    link(f"{side}_forearm", 1.5, cyl_inertia(1.5, 0.035, 0.25), '<cylinder radius="0.035" length="0.23"/>', (0, 0, -0.125))
    joint(f"{side}_wrist_yaw", f"{side}_forearm", f"{side}_wrist_yaw_link", (0, 0, -0.25), Z, -1.5, 1.5, 20)
    small(f"{side}_wrist_yaw_link")
    joint(f"{side}_wrist_pitch", f"{side}_wrist_yaw_link", f"{side}_wrist_pitch_link", (0, 0, 0), Y, -1.2, 1.2, 20)
    small(f"{side}_wrist_pitch_link")
    joint(f"{side}_wrist_roll", f"{side}_wrist_pitch_link", f"{side}_hand", (0, 0, 0), X, -1.5, 1.5, 20)
    link(f"{side}_hand", 0.5, box_inertia(0.5, 0.08, 0.03, 0.12), '<box size="0.08 0.03 0.12"/>', (0, 0, -0.07))

body = "\n".join(parts)
OUT.write_text(
    '<?xml version="1.0"?>\n'
    '<!-- motion_humanoid: generated by scripts/make_humanoid.py; Apache-2.0 (this repository). -->\n'
    f'<robot name="motion_humanoid">\n{body}\n</robot>\n')
print(f"wrote {OUT}")
