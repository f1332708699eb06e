# Three leaps with their landings, planned as one multi-phase problem: each leap is the paper's
# (double support, hind stance 0.16 s, flight landing on the front foot), its front stance and a
# double stance of at least 0.4 s in which the robot gathers itself for the next one; after the
# third landing a double stance to rest, 0.5 m ahead. The margins of leap_land (GRFs and friction
# below what the floor gives, torques within 80 % of the actuator limit, knees clear of the
# ground), the torso within ±12° and front stances of at least 50 ms: with leap_land's ±20° and
# 30 ms the torso pitched further at each landing, near a fall after the third, with the motors
# at their torque limit (docs/robustness.md, "The bound").
name: bound
description: "three leaps, each landing on the front foot then both feet; double stance to rest"
formulation: proposed
nodes: 10
grf_degree: 5
swing_degree: 5
initial: {posture: crouch, x_com: 0.0}
phases:
  - {type: double_stance, duration: 0.2}
  - {type: hind_stance, duration: 0.16}
  - {type: aerial, duration: {min: 0.05, max: 0.5, guess: 0.15}}
  - {type: front_stance, duration: {min: 0.05, max: 0.3, guess: 0.08}}
  - {type: double_stance, duration: {min: 0.4, max: 0.8, guess: 0.5}}
  - {type: hind_stance, duration: 0.16}
  - {type: aerial, duration: {min: 0.05, max: 0.5, guess: 0.15}}
  - {type: front_stance, duration: {min: 0.05, max: 0.3, guess: 0.08}}
  - {type: double_stance, duration: {min: 0.4, max: 0.8, guess: 0.5}}
  - {type: hind_stance, duration: 0.16}
  - {type: aerial, duration: {min: 0.05, max: 0.5, guess: 0.15}}
  - {type: front_stance, duration: {min: 0.05, max: 0.3, guess: 0.08}}
  - {type: double_stance, duration: {min: 0.3, max: 1.0, guess: 0.5}}
bounds:
  grf: {fx: [-25, 25], fz: [0, 25], friction: 0.5}
  joint_velocity: 30
  torso_deg: [-12, 12]
  clearance: 0.01
  knee_clearance: 0.03
constraints:
  - {name: final_com, x: 0.5, z: [0.16, 0.18]}
  - {name: final_rest}
  - {name: final_static}
  - {name: final_support, min_share: 0.3, whole_phase: true}
  - {name: final_posture, torso_deg: [-5, 5], knee_deg: [-140, -40]}
costs:
  - {name: travel_distance, weight: 1.0}
  - {name: grf_l2, weight_fx: 1.0e-3, weight_fz: 1.0e-3}
  - {name: swing_smoothness, weight: 1.0e-6}
