# bezier_leap robot model — the single source of truth (paper Table 1).
# Every other description of the robot (the CasADi/numpy model in bezier_leap/model.py,
# the generated URDF for Pinocchio and the generated MJCF for MuJoCo) is derived from this file.
# Units: kg, m, kg m^2, s, rad, N m.
name: bezier_leap_planar5
reference:          # Table 1 reference values
  m0: 1.9           # [kg]  "total mass" of the paper; the link masses below sum to 31/30 m0
  l0: 0.3           # [m]   torso length
  # J0 = m0 l0^2 / 12 [kg m^2] (the torso inertia with the leg mass lumped onto it)
gravity: 9.81       # [m/s^2]
# Link masses, lengths and inertias as fractions of m0, l0, J0 (Table 1).
# Each link's CoM is at its midpoint; inertias are about the link CoM.
links:
  torso: {mass: 0.6666666666666666, length: 1.0, inertia: 0.6666666666666666}   # 2/3 m0, l0, 2/3 J0
  thigh: {mass: 0.16666666666666666, length: 0.5, inertia: 1.0e-4}              # 1/6 m0, l0/2, 1e-4 J0
  shank: {mass: 0.016666666666666666, length: 0.5, inertia: 1.0e-4}             # 1/60 m0, l0/2, 1e-4 J0
# Joint ranges [rad] (hip: thigh relative to torso axis; knee: shank relative to thigh),
# velocity limit [rad/s] (Table 3) and actuator torque limit [N m] (per joint).
joints:
  hip:  {lower: -3.14159, upper: 0.52360}    # [-180 deg, 30 deg]
  knee: {lower: -2.96706, upper: -0.08727}  # [-170 deg, -5 deg]: the knee never straightens or inverts
  velocity_limit: 30.0                      # [rad/s]
  torque_limit: 10.0                        # [N m] clamp in the bridge; the planner reports peak torques
# Named postures: body angles q_b = (q_tor, q_F1, q_F2, q_H1, q_H2) [deg].
postures:
  crouch: [0.0, -20.0, -140.0, -20.0, -140.0]   # Table 3 start: feet under the hips, CoM 0.0918 m
# Simulation geometry and contact (not part of Table 1; used by bezier_leap/robot_description.py).
# The kinematic foot point of the model is the shank end = the centre of the foot sphere.
# The generated MJCF puts the ground plane at z = -foot_radius, so "foot on the ground" is
# foot point z = 0 in the model, the planner and MuJoCo alike.
mujoco:
  timestep: 0.00025           # [s]
  foot_radius: 0.01           # [m]  foot sphere radius (collision geom, condim 3)
  link_radius: 0.008          # [m]  capsule radius of the link geoms (collide with the ground only)
  friction: 1.0               # [-]  sliding friction (the planner uses mu = 0.7, Table 3)
  solref: [0.002, 1.0]        # contact solref (timeconst, dampratio)
  solimp: [0.95, 0.99, 0.001] # contact solimp (dmin, dmax, width)
  impratio: 10.0
  cone: elliptic
