"""controller_node: the 4 kHz plan-execution controller (paper §4, Table 5).

ROS-free core (importable and testable without rclpy):

* :mod:`controller_node.schedule` — per-phase precomputation of a plan (Bézier evaluators for
  GRFs and swing joints, stance-foot targets from the plan nodes, closed-form planned CoM) and
  the phase schedule (time-based, optionally shifted by detected touchdown);
* :mod:`controller_node.control_law` — the control law: stance ``τ = −J_legᵀ F_des`` plus a
  small capped stance impedance, swing Cartesian impedance, hold/landing and damping;
* :mod:`controller_node.supervisor` — the mode machine (idle / armed / running / hold /
  damping), time anchoring, stale/non-finite state handling, deterministic answers;
* :mod:`controller_node.safety` — plan checks and state checks;
* :mod:`controller_node.loop` — the real-time deadline loop and its timing statistics;
* :mod:`controller_node.bench` — the controller benchmark;
* :mod:`controller_node.leg_dynamics` — the legs' inverse-dynamics feed-forward and the planned
  foot-relative-to-CoM trajectories, precomputed per plan;
* :mod:`controller_node.offline` — closed loop against MuJoCo (or hw_bridge's LockstepSim) in one
  process (tests, tuning); :mod:`controller_node.handmade` — plans built by hand (hold, stand-up).

Only :mod:`controller_node.node` imports rclpy and the generated messages; it exchanges the hot-path
messages as bytes through :mod:`bezier_leap.cdr`.
"""
