# Stand up with regularized GRFs (paper eq. 36: weights 1 on F_x^2 and 0.6 on F_z^2 at the nodes).
name: standup_smooth
description: "Table 3 stand-up with the GRF regularization of eq. 36"
formulation: proposed
nodes: 20
grf_degree: 5
initial: {posture: crouch, x_com: 0.0}
phases:
  - {type: double_stance, duration: {min: 0.5, max: 3.0, guess: 0.7}}
bounds:
  grf: {fx: [-30, 30], fz: [0, 30], friction: 0.7}
  joint_velocity: 30
  torque: 0                 # the paper's stand-up: joint torques reported, not bounded
constraints:
  - {name: final_com, x: initial, z: 0.18}
  - {name: final_rest}
costs:
  - {name: grf_l2, weight_fx: 1.0, weight_fz: 0.6}
