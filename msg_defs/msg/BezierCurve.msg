# A scalar Bezier polynomial on the local time interval [0, duration].
#   value(t) = sum_i coefficients[i] * C(n,i) * s^i * (1-s)^(n-i),  s = t / duration,
# with degree n = len(coefficients) - 1.
# Units of the coefficients are those of the curve named by `name`:
#   "fx", "fz"                    ground reaction force on the foot [N] (force the ground applies to the robot)
#   "q_F1", "q_F2", "q_H1", "q_H2" joint angle [rad] (hip: thigh vs torso axis; knee: shank vs thigh)
string name
float64 duration        # [s], > 0; the curve's local time runs from 0 to duration
float64[] coefficients  # Bernstein coefficients, index 0 = value at t = 0, last = value at t = duration
