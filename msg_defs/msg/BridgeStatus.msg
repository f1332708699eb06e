# hw_bridge status, published at a low rate (default 50 Hz) and on every state change.
string STATE_OK=ok                # commands are applied
string STATE_DAMPING=damping      # command timeout or invalid command: damping until a fresh valid command
string STATE_ESTOP=estop          # e-stop latched: damping until released
string STATE_FAULT=fault          # driver lost: damping (if the driver still answers), needs reset
std_msgs/Header header
string state
string fault                      # human-readable reason, empty if none
string driver                     # "mujoco" or "udp"
bool lockstep                     # true: simulation advances only after each command
bool paused
uint64 steps                      # physics/driver steps since reset
float64 sim_time                  # [s] simulation time (0 for real drivers)
float64 command_age_ms            # [ms] age of the last valid command
uint64 commands_rejected          # commands rejected (non-finite, wrong mode, negative gains)
uint64 torque_clamps              # joint torques clamped to the limit
uint64 joint_limit_hits           # ticks where the joint-limit guard acted
