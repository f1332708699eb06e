# One contact phase of a planned motion.
string DOUBLE_STANCE=double_stance
string HIND_STANCE=hind_stance
string FRONT_STANCE=front_stance
string AERIAL=aerial

string type             # one of the constants above
float64 t_start         # [s] absolute start time of the phase (the plan starts at 0)
float64 duration        # [s] > 0
FootForce[] grf         # one entry per stance foot (none in aerial phases)
BezierCurve[] swing     # swing-joint angle curves [rad], one per swinging joint, named "q_F1" ... "q_H2"
# Optimization nodes of the phase (N nodes), row-major arrays:
float64[] node_t        # [s] absolute node times, length N
float64[] node_q        # N x 7, q = (x_com [m], z_com [m], q_tor, q_F1, q_F2, q_H1, q_H2 [rad])
float64[] node_dq       # N x 7, time derivative of q [m/s, rad/s]
string extra_json       # JSON object with further per-phase keys of the plan file; "{}" if none
