# How the plan was obtained and how well it satisfies its constraints.
string status           # solver return status, e.g. "Solve_Succeeded", "Infeasible_Problem_Detected"
bool success            # true only if the solver converged and the plan passed validation
float64 solve_time_s    # [s] wall time of the solve (excluding the one-time build)
uint32 iterations       # solver iterations
float64 max_violation   # max constraint violation (nodes and dense grid) in the constraint's units
float64 cost            # objective value at the solution
string extra_json       # JSON object with further report keys (self-check, peak torques, ...); "{}" if none
