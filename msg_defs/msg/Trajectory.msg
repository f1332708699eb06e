# A planned motion: a sequence of contact phases whose GRFs and swing joints are Bezier curves.
# This is the ROS form of the plan file (bezier_leap/plan@1 JSON, see docs/plan_format.md);
# bezier_leap.plan converts both ways without loss.
std_msgs/Header header
string format               # "bezier_leap/plan@1"
string task                 # task name, e.g. "standup", "leap", "jump"
float64[7] initial_q        # q at t = 0: (x_com [m], z_com [m], q_tor, q_F1, q_F2, q_H1, q_H2 [rad])
float64[7] initial_dq       # dq at t = 0 [m/s, rad/s]
ContactPhase[] phases       # in time order, contiguous: phases[k+1].t_start = phases[k].t_start + duration
SolverReport report
string extra_json           # JSON object with any further plan keys (self-check, task spec, ...); "{}" if none
