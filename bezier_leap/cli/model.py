"""`bezier_leap model`: print the robot model (Table 1) and check a posture; optionally write
the generated URDF/MJCF."""
from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from bezier_leap.model import FEET, default_model
from bezier_leap.robot_description import mjcf_string, urdf_string


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--posture", default="crouch", help="named posture to check (config/robot.yaml)")
    parser.add_argument("--urdf", type=Path, help="write the generated URDF here")
    parser.add_argument("--mjcf", type=Path, help="write the generated MJCF here")


def run(args: argparse.Namespace) -> int:
    model = default_model()
    p = model.params
    print(f"robot model from {p.source}" if getattr(p, "source", None) else "robot model")
    print(f"{'link':8s} {'mass [kg]':>10s} {'length [m]':>11s} {'inertia [kg m^2]':>17s}")
    for name in ("torso", "thigh", "shank"):
        link = getattr(p, name)
        print(f"{name:8s} {link.mass:10.5f} {link.length:11.4f} {link.inertia:17.4e}")
    print(f"total mass {model.mass:.6f} kg (sum of the links; = 31/30 m0 with m0 = {p.m0} kg)")
    try:
        q = model.posture_state(args.posture)
    except (KeyError, ValueError) as exc:
        print(f"unknown posture {args.posture!r}: {exc}")
        return 2
    feet = {f: model.foot_position_np(q, f) for f in FEET}
    hips = {f: model.hip_position_np(q, f) for f in FEET}
    print(f"posture '{args.posture}': q_b = {np.round(np.degrees(q[2:]), 3).tolist()} deg")
    for f in FEET:
        d = feet[f] - hips[f]
        print(f"  {f:5s} foot at ({feet[f][0]:+.4f}, {feet[f][1]:+.4f}) m, "
              f"{-d[1]:.4f} m below its hip, {d[0]:+.2e} m ahead of it")
    print(f"  feet {abs(feet['front'][0] - feet['hind'][0]):.4f} m apart, CoM {q[1]:.4f} m above the ground")
    h = model.centroidal_momentum_np(q, np.zeros(7))
    assert all(math.isfinite(v) for v in h)
    if args.urdf:
        args.urdf.write_text(urdf_string(p))
        print(f"wrote {args.urdf}")
    if args.mjcf:
        args.mjcf.write_text(mjcf_string(p))
        print(f"wrote {args.mjcf}")
    return 0
