# Stand up (paper §3.2, Table 3): double stance from the crouch to a CoM height of 0.18 m,
# starting and ending at rest, x_com(t_f) = x_com(t_0). Cost 0: the feasibility problem (eq. 33).
name: standup
description: "Table 3 stand-up: double stance, crouch -> CoM 0.18 m, at rest at both ends"
formulation: proposed
nodes: 20
grf_degree: 5
initial: {posture: crouch, x_com: 0.0}
phases:
  - {type: double_stance, duration: {min: 0.5, max: 3.0, guess: 0.7}}   # t_f >= 0.5 s
bounds:
  grf: {fx: [-30, 30], fz: [0, 30], friction: 0.7}   # per foot [N], |F_x| <= 0.7 F_z
  joint_velocity: 30                                 # [rad/s]
  torque: 0                                          # the paper's stand-up: joint torques reported, not bounded
constraints:
  - {name: final_com, x: initial, z: 0.18}
  - {name: final_rest}
costs: []
