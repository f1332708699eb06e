# Forward leap (paper §4): double support -> hind stance (the front leg swings) -> aerial,
# landing on the front leg; maximize the travel distance. The paper's executed timing:
# double support 0.2 s, hind stance 0.16 s; the flight time is free.
name: leap
description: "paper §4 leap: double support 0.2 s, hind stance 0.16 s, flight landing on the front foot"
formulation: proposed
nodes: 10
grf_degree: 5
swing_degree: 5
initial: {posture: crouch, x_com: 0.0}
phases:
  - {type: double_stance, duration: 0.2}
  - {type: hind_stance, duration: 0.16}
  - {type: aerial, duration: {min: 0.03, max: 0.5, guess: 0.15}, lands: front}
bounds:
  grf: {fx: [-30, 30], fz: [0, 30], friction: 0.7}
  joint_velocity: 30
  torso_deg: [-45, 45]
  clearance: 0.005          # swing feet stay 5 mm above the ground [m]
  torque: 0                 # the paper's leap: joint torques reported, not bounded
constraints:
  # land ready to take the impact: torso near level, CoM not below the crouch, knees not folded
  - {name: final_posture, torso_deg: [-15, 15], knee_deg: [-150, -30]}
  - {name: final_com, x: null, z: [0.09, 0.25]}
costs:
  - {name: travel_distance, weight: 1.0}
  - {name: grf_l2, weight_fx: 1.0e-5, weight_fz: 1.0e-5}
  - {name: swing_smoothness, weight: 1.0e-7}
# the monotone barrier update reaches the leap the baseline reaches; the adaptive one converges to
# another local optimum (0.016 % shorter) whose execution touches the ground with a knee after the
# landing in the demo (docs/performance.md)
solver: {mu_strategy: monotone}
