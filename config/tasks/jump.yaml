# Full four-phase jump (paper §2.3, Fig. 3): double stance -> hind stance -> aerial -> front
# stance, with the inelastic impact map at the front-foot touchdown, ending at rest on the
# front leg (CoM over the front foot, zero momentum, in static balance).
name: jump
description: "double stance -> hind stance -> aerial -> front stance (impact map), ending at rest"
formulation: proposed
nodes: 10
grf_degree: 5
swing_degree: 5
initial: {posture: crouch, x_com: 0.0}
phases:
  - {type: double_stance, duration: 0.2}
  - {type: hind_stance, duration: {min: 0.1, max: 0.3, guess: 0.16}}
  - {type: aerial, duration: {min: 0.05, max: 0.4, guess: 0.12}}
  - {type: front_stance, duration: {min: 0.2, max: 1.0, guess: 0.4}}
bounds:
  grf: {fx: [-30, 30], fz: [0, 30], friction: 0.7}
  joint_velocity: 30
  torso_deg: [-45, 45]
  clearance: 0.005
constraints:
  - {name: min_distance, distance: 0.15}       # CoM travels at least 15 cm forward [m]
  - {name: final_com, x: null, z: [0.12, 0.25]}
  - {name: final_rest}
  - {name: final_static}
  - {name: final_posture, torso_deg: [-10, 10]}
costs:
  - {name: grf_l2, weight_fx: 1.0, weight_fz: 0.6}
  - {name: swing_smoothness, weight: 1.0e-5}
