# controller_node diagnostics, published at a low rate (default 50 Hz).
string MODE_IDLE=idle             # no plan or not started: damping
string MODE_ARMED=armed           # a plan is loaded and checked, waiting for start
string MODE_RUNNING=running       # executing a plan
string MODE_HOLD=hold             # plan finished: holding the final posture
string MODE_DAMPING=damping       # fault (stale state, bad plan): damping
std_msgs/Header header
string mode
string fault                      # reason for damping, empty if none
string task                       # task of the plan being executed
string phase                      # current phase type, empty if none
int32 phase_index                 # -1 if none
float64 plan_time                 # [s] time since the plan started
uint64 ticks                      # control ticks since start
uint64 overruns                   # ticks that started later than one period after their deadline
float64 rate_hz_mean              # [Hz] mean loop rate over the last window
float64 period_p99_us             # [us] 99th percentile tick period over the last window
float64 period_max_us             # [us] max tick period over the last window
float64 tick_p99_us               # [us] 99th percentile compute time of one tick over the last window
float64 state_age_ms              # [ms] age of the newest joint state at the last tick
float64[4] tau                    # [N m] last commanded torque (q_F1, q_F2, q_H1, q_H2)
float64[2] com_error              # [m] planned - estimated CoM (x, z) at the last tick
uint32 replans_requested          # feedback re-plans asked of the planner for the running plan
uint32 replans_adopted            # of them, answers taken into force
uint32 replans_failed             # answers that failed (the plan in force stayed) or came too late
float64 replan_latency_median_ms  # [ms] median wall time from request to answer (NaN: none yet)
