# Command to the four actuated joints, in the order (q_F1, q_F2, q_H1, q_H2).
# The bridge applies, per joint j, on a state measured a time a after header.stamp:
#   tau_j = effort[j] + kp[j] * (position[j] + velocity[j] * a' - q_j) + kd[j] * (velocity[j] - dq_j)
# with a' = min(a, 2 ms) (the position target moves on at the velocity target, then holds),
# then clamps tau_j to the torque limit. kp = kd = 0 gives pure torque control.
uint8 MODE_TORQUE=0         # apply the law above
uint8 MODE_DAMPING=1        # ignore the targets, apply tau = -kd_safe * dq (safe stop)
std_msgs/Header header      # stamp: the stamp of the state the command answers (sim time in simulation)
uint64 sequence             # increases by one per command; lockstep: equals the state sequence it answers
uint8 mode
float64[4] effort           # [N m] feed-forward torque
float64[4] position         # [rad] joint position target
float64[4] velocity         # [rad/s] joint velocity target
float64[4] kp               # [N m / rad] joint stiffness, >= 0
float64[4] kd               # [N m s / rad] joint damping, >= 0
