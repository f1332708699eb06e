"""controller_node: the 4 kHz plan-execution controller (paper §4, Table 5).

ROS-free (importable and testable without rclpy): :mod:`.kinematics` (the float kinematics),
:mod:`.gains` (Table 5 gains and law options), :mod:`.schedule` (per-phase precomputation and the
phase schedule), :mod:`.leg_dynamics` (leg inverse-dynamics feed-forward tables),
:mod:`.tracking_law` (the plan-tracking law), :mod:`.post_plan` (balance, hold and landing laws),
:mod:`.grf_distribution`, :mod:`.plan_checks`, :mod:`.executor` (the mode machine), :mod:`.loop`
(the real-time deadline loop), :mod:`.closed_loop` (closed loop against the shared simulation) and
:mod:`.bench`. Only :mod:`.node` imports rclpy and the generated messages.
"""
