"""URDF (Pinocchio) and MJCF (MuJoCo) descriptions generated from :class:`RobotParams`.

Both use the torso as base (``q_t = (x_t, z_t, q_tor, q_F1, q_F2, q_H1, q_H2)``; see
``bezier_leap.model`` for the conversion to the CoM base); every hinge turns about −y. Frames,
inertias and the contact set-up (ground plane, collision groups, fall detection):
docs/robot_description.md.
"""

from __future__ import annotations

import math
from xml.sax.saxutils import quoteattr

from .robot_params import RobotParams, load_robot_params

__all__ = [
    "JOINT_NAMES",
    "ACTUATED_JOINTS",
    "FOOT_SITES",
    "FOOT_GEOMS",
    "urdf_string",
    "mjcf_string",
    "CONTACT_MODES",
    "posture_keyframes",
    "shank_capsule_length",
    "link_ground_contact_z",
]

JOINT_NAMES = ("root_x", "root_z", "root_pitch", "front_hip", "front_knee", "hind_hip", "hind_knee")
ACTUATED_JOINTS = JOINT_NAMES[3:]
FOOT_SITES = {"front": "front_foot", "hind": "hind_foot"}   # MJCF sites / URDF frames
FOOT_GEOMS = {"front": "front_foot", "hind": "hind_foot"}   # MJCF collision geoms
CONTACT_MODES = ("all", "feet", "none")
_AXIS = "0 -1 0"


def shank_capsule_length(p: RobotParams) -> float:
    """[m] length of the shank's collision capsule from the knee along the shank (it stops short
    of the foot sphere)."""
    l2 = p.shank.length
    return max(l2 - p.mujoco.foot_radius, 0.5 * l2)


def link_ground_contact_z(p: RobotParams) -> float:
    """[m] height of a point on a link capsule's axis (torso, thigh, shank) below which that
    capsule touches the MJCF ground: the plane is at ``z = −foot_radius`` and the capsule radius is
    ``link_radius``, so ``link_radius − foot_radius`` (−2 mm with config/robot.yaml). The capsules
    are straight segments, so their lowest axis points are their end points: hips, knees and the
    shank capsule ends (:func:`shank_capsule_length` from the knee)."""
    return p.mujoco.link_radius - p.mujoco.foot_radius


def _f(x: float) -> str:
    return repr(float(x))


def _legs(p: RobotParams):
    half = 0.5 * p.l0
    return (("front", half), ("hind", -half))


# ----------------------------------------------------------------------------------- URDF

def urdf_string(params: RobotParams | None = None) -> str:
    """URDF of the planar robot (torso base, prismatic x/z + revolute pitch)."""
    p = params if params is not None else load_robot_params()
    big = 1.0e6

    def inertial(mass, length, inertia):
        I = _f(inertia)
        return (f'    <inertial>\n      <origin xyz="{_f(0.5 * length)} 0 0" rpy="0 0 0"/>\n'
                f'      <mass value="{_f(mass)}"/>\n'
                f'      <inertia ixx="{I}" ixy="0" ixz="0" iyy="{I}" iyz="0" izz="{I}"/>\n'
                f'    </inertial>\n')

    def visual(length, radius):
        # cylinder along local x (URDF cylinders are along z: rotate by +90 deg about y)
        return (f'    <visual>\n      <origin xyz="{_f(0.5 * length)} 0 0" rpy="0 {_f(math.pi / 2)} 0"/>\n'
                f'      <geometry><cylinder radius="{_f(radius)}" length="{_f(length)}"/></geometry>\n'
                f'    </visual>\n')

    r = p.mujoco.link_radius
    out = [f'<?xml version="1.0"?>\n<robot name={quoteattr(p.name)}>\n',
           '  <link name="world"/>\n  <link name="base_x"/>\n  <link name="base_z"/>\n',
           f'  <joint name="root_x" type="prismatic">\n    <parent link="world"/>\n    <child link="base_x"/>\n'
           f'    <origin xyz="0 0 0" rpy="0 0 0"/>\n    <axis xyz="1 0 0"/>\n'
           f'    <limit lower="{-big}" upper="{big}" effort="0" velocity="{big}"/>\n  </joint>\n',
           f'  <joint name="root_z" type="prismatic">\n    <parent link="base_x"/>\n    <child link="base_z"/>\n'
           f'    <origin xyz="0 0 0" rpy="0 0 0"/>\n    <axis xyz="0 0 1"/>\n'
           f'    <limit lower="{-big}" upper="{big}" effort="0" velocity="{big}"/>\n  </joint>\n',
           f'  <joint name="root_pitch" type="revolute">\n    <parent link="base_z"/>\n    <child link="torso"/>\n'
           f'    <origin xyz="0 0 0" rpy="0 0 0"/>\n    <axis xyz="{_AXIS}"/>\n'
           f'    <limit lower="{-big}" upper="{big}" effort="0" velocity="{big}"/>\n  </joint>\n']
    # torso: frame at the torso centre; inertial at the origin
    I = _f(p.torso.inertia)
    out.append(f'  <link name="torso">\n    <inertial>\n      <origin xyz="0 0 0" rpy="0 0 0"/>\n'
               f'      <mass value="{_f(p.torso.mass)}"/>\n'
               f'      <inertia ixx="{I}" ixy="0" ixz="0" iyy="{I}" iyz="0" izz="{I}"/>\n    </inertial>\n'
               f'    <visual>\n      <origin xyz="0 0 0" rpy="0 {_f(math.pi / 2)} 0"/>\n'
               f'      <geometry><cylinder radius="{_f(r)}" length="{_f(p.l0)}"/></geometry>\n    </visual>\n'
               f'  </link>\n')
    (hip_lo, hip_hi), (knee_lo, knee_hi) = p.hip_range, p.knee_range
    eff, vel = _f(p.torque_limit), _f(p.velocity_limit)
    for leg, x_hip in _legs(p):
        out.append(f'  <link name="{leg}_thigh">\n' + inertial(p.thigh.mass, p.thigh.length, p.thigh.inertia)
                   + visual(p.thigh.length, r) + '  </link>\n')
        out.append(f'  <link name="{leg}_shank">\n' + inertial(p.shank.mass, p.shank.length, p.shank.inertia)
                   + visual(p.shank.length, r) + '  </link>\n')
        out.append(f'  <link name="{leg}_foot"/>\n')
        out.append(f'  <joint name="{leg}_hip" type="revolute">\n    <parent link="torso"/>\n'
                   f'    <child link="{leg}_thigh"/>\n    <origin xyz="{_f(x_hip)} 0 0" rpy="0 0 0"/>\n'
                   f'    <axis xyz="{_AXIS}"/>\n'
                   f'    <limit lower="{_f(hip_lo)}" upper="{_f(hip_hi)}" effort="{eff}" velocity="{vel}"/>\n'
                   f'  </joint>\n')
        out.append(f'  <joint name="{leg}_knee" type="revolute">\n    <parent link="{leg}_thigh"/>\n'
                   f'    <child link="{leg}_shank"/>\n    <origin xyz="{_f(p.thigh.length)} 0 0" rpy="0 0 0"/>\n'
                   f'    <axis xyz="{_AXIS}"/>\n'
                   f'    <limit lower="{_f(knee_lo)}" upper="{_f(knee_hi)}" effort="{eff}" velocity="{vel}"/>\n'
                   f'  </joint>\n')
        out.append(f'  <joint name="{leg}_foot_fixed" type="fixed">\n    <parent link="{leg}_shank"/>\n'
                   f'    <child link="{leg}_foot"/>\n    <origin xyz="{_f(p.shank.length)} 0 0" rpy="0 0 0"/>\n'
                   f'  </joint>\n')
    out.append('</robot>\n')
    return "".join(out)


# ----------------------------------------------------------------------------------- MJCF

def posture_keyframes(params: RobotParams) -> dict[str, list[float]]:
    """Torso-base qpos per YAML posture, torso centre at x = 0, lower foot point at z = 0."""
    p = params
    keys = {}
    for name, qb in p.postures.items():
        q_tor = qb[0]
        zs = []
        for (hip, knee), (_, x_hip) in zip(((qb[1], qb[2]), (qb[3], qb[4])), _legs(p)):
            a1 = q_tor + hip
            zs.append(x_hip * math.sin(q_tor) + p.thigh.length * math.sin(a1)
                      + p.shank.length * math.sin(a1 + knee))
        keys[name] = [0.0, -min(zs), *qb]
    return keys


def mjcf_string(
    params: RobotParams | None = None,
    contact: str = "all",
    joint_limits: bool = True,
    keyframes: dict[str, list[float]] | None = None,
) -> str:
    """MJCF of the planar robot.

    ``contact``: ``"all"`` (feet and links collide with the ground: falls are detectable),
    ``"feet"`` (only the foot spheres collide), ``"none"`` (contact disabled, e.g. for
    free-flight dynamics checks). ``joint_limits`` adds the YAML hip/knee ranges as MuJoCo joint
    limits. ``keyframes``: ``{name: qpos (7 values, torso base)}``; default (None): one key per
    YAML posture with the torso at x = 0 and the lower foot point at z = 0 (on the ground).
    """
    p = params if params is not None else load_robot_params()
    if contact not in CONTACT_MODES:
        raise ValueError(f"contact: expected one of {CONTACT_MODES}, got {contact!r}")
    mj = p.mujoco
    rf, rl = mj.foot_radius, mj.link_radius
    link_ct = 'contype="2" conaffinity="0"' if contact == "all" else 'contype="0" conaffinity="0"'
    foot_ct = 'contype="2" conaffinity="0"' if contact in ("all", "feet") else 'contype="0" conaffinity="0"'
    solref = " ".join(_f(x) for x in mj.solref)
    solimp = " ".join(_f(x) for x in mj.solimp)
    fric = f'{_f(mj.friction)} 0.005 0.0001'
    flag = '    <flag contact="disable"/>\n' if contact == "none" else ""

    def inertial(mass, pos_x, inertia):
        I = _f(inertia)
        return (f'<inertial pos="{_f(pos_x)} 0 0" mass="{_f(mass)}" diaginertia="{I} {I} {I}"/>')

    def jrange(lo_hi):
        if not joint_limits:
            return 'limited="false"'
        return f'limited="true" range="{_f(lo_hi[0])} {_f(lo_hi[1])}"'

    lines = [
        f'<mujoco model={quoteattr(p.name)}>',
        '  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>',
        f'  <option timestep="{_f(mj.timestep)}" gravity="0 0 {_f(-p.gravity)}" cone="{mj.cone}" '
        f'impratio="{_f(mj.impratio)}">',
        flag.rstrip("\n") if flag else None,
        '  </option>',
        '  <default>',
        f'    <geom condim="3" friction="{fric}" solref="{solref}" solimp="{solimp}" mass="0" density="0"/>',
        '    <joint damping="0" armature="0" frictionloss="0"/>',
        '  </default>',
        '  <worldbody>',
        f'    <geom name="ground" type="plane" pos="0 0 {_f(-rf)}" size="0 0 1" contype="1" conaffinity="2" '
        'rgba="0.8 0.8 0.8 1"/>',
        '    <light name="light" pos="0 -2 3" dir="0 1 -1.5" directional="true"/>',
        '    <body name="torso" pos="0 0 0">',
        '      <joint name="root_x" type="slide" axis="1 0 0" pos="0 0 0" limited="false"/>',
        '      <joint name="root_z" type="slide" axis="0 0 1" pos="0 0 0" limited="false"/>',
        f'      <joint name="root_pitch" type="hinge" axis="{_AXIS}" pos="0 0 0" limited="false"/>',
        f'      {inertial(p.torso.mass, 0.0, p.torso.inertia)}',
        f'      <geom name="torso" type="capsule" fromto="{_f(-0.5 * p.l0)} 0 0 {_f(0.5 * p.l0)} 0 0" '
        f'size="{_f(rl)}" {link_ct} rgba="0.2 0.4 0.8 1"/>',
    ]
    l1, l2 = p.thigh.length, p.shank.length
    shank_end = shank_capsule_length(p)  # capsule stops short of the foot sphere
    for leg, x_hip in _legs(p):
        lines += [
            f'      <body name="{leg}_thigh" pos="{_f(x_hip)} 0 0">',
            f'        <joint name="{leg}_hip" type="hinge" axis="{_AXIS}" pos="0 0 0" {jrange(p.hip_range)}/>',
            f'        {inertial(p.thigh.mass, 0.5 * l1, p.thigh.inertia)}',
            f'        <geom name="{leg}_thigh" type="capsule" fromto="0 0 0 {_f(l1)} 0 0" size="{_f(rl)}" '
            f'{link_ct} rgba="0.3 0.7 0.3 1"/>',
            f'        <body name="{leg}_shank" pos="{_f(l1)} 0 0">',
            f'          <joint name="{leg}_knee" type="hinge" axis="{_AXIS}" pos="0 0 0" {jrange(p.knee_range)}/>',
            f'          {inertial(p.shank.mass, 0.5 * l2, p.shank.inertia)}',
            f'          <geom name="{leg}_shank" type="capsule" fromto="0 0 0 {_f(shank_end)} 0 0" size="{_f(rl)}" '
            f'{link_ct} rgba="0.7 0.5 0.2 1"/>',
            f'          <geom name="{leg}_foot" type="sphere" pos="{_f(l2)} 0 0" size="{_f(rf)}" '
            f'{foot_ct} rgba="0.9 0.2 0.2 1"/>',
            f'          <site name="{leg}_foot" pos="{_f(l2)} 0 0" size="{_f(1.2 * rf)}" rgba="1 0 0 0.3"/>',
            '        </body>',
            '      </body>',
        ]
    lines += ['    </body>', '  </worldbody>', '  <actuator>']
    tl = _f(p.torque_limit)
    for j in ACTUATED_JOINTS:
        lines.append(f'    <motor name="{j}" joint="{j}" gear="1" ctrllimited="true" ctrlrange="-{tl} {tl}"/>')
    lines += ['  </actuator>', '  <sensor>']
    for leg in ("front", "hind"):
        lines.append(f'    <touch name="{leg}_foot_touch" site="{leg}_foot"/>')
    lines.append('  </sensor>')
    if keyframes is None:
        keyframes = posture_keyframes(p)
    if keyframes:
        lines.append('  <keyframe>')
        for name, qpos in keyframes.items():
            if len(qpos) != 7:
                raise ValueError(f"keyframes[{name!r}]: expected 7 qpos values, got {len(qpos)}")
            lines.append(f'    <key name={quoteattr(name)} qpos="{" ".join(_f(x) for x in qpos)}"/>')
        lines.append('  </keyframe>')
    lines.append('</mujoco>')
    return "\n".join(x for x in lines if x is not None) + "\n"
