# A full jump (paper §2.3, Fig. 3) that ends at rest on both feet: double stance -> hind stance ->
# aerial -> front stance (impact map at the front-foot touchdown) -> double stance (impact map at
# the hind-foot touchdown), ending at rest in static balance. Margins for the execution: GRFs and
# friction below what the floor gives, torques within 80 % of the actuator limit (the default),
# knees clear of the ground.
name: jump
description: "double stance -> hind stance -> aerial -> front stance -> double stance, ending at rest"
formulation: proposed
nodes: 10
grf_degree: 5
swing_degree: 5
initial: {posture: crouch, x_com: 0.0}
phases:
  - {type: double_stance, duration: 0.2}
  - {type: hind_stance, duration: {min: 0.1, max: 0.3, guess: 0.16}}
  - {type: aerial, duration: {min: 0.1, max: 0.4, guess: 0.15}}
  - {type: front_stance, duration: {min: 0.06, max: 0.3, guess: 0.1}}
  - {type: double_stance, duration: {min: 0.3, max: 1.0, guess: 0.5}}
bounds:
  grf: {fx: [-25, 25], fz: [0, 25], friction: 0.5}
  joint_velocity: 30
  torso_deg: [-20, 20]
  clearance: 0.01
  knee_clearance: 0.03
constraints:
  - {name: min_distance, distance: 0.15}       # CoM travels at least 15 cm forward [m]
  - {name: final_com, x: null, z: [0.13, 0.18]}
  - {name: final_rest}
  - {name: final_static}
  - {name: final_posture, torso_deg: [-5, 5], knee_deg: [-140, -40]}
costs:
  - {name: grf_l2, weight_fx: 1.0, weight_fz: 0.6}
  - {name: swing_smoothness, weight: 1.0e-4}
