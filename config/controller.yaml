# controller_node parameters and gains (paper §4, Table 5). Units: N/m, N s/m, N m/rad, s.
# This file is a valid ROS 2 parameters file (`--ros-args --params-file config/controller.yaml`);
# the node also loads it by itself as its defaults, and controller_node.gains.load_gains
# reads the `gains` and `law` sections without ROS. Nested keys are ROS parameters with dotted
# names, e.g. `-p gains.aerial.front.kp:=600.0` or `-p law.touchdown:=kinematic`.
controller:
  ros__parameters:
    mode: lockstep            # lockstep: answer every /joint_states message (simulated time);
                              # realtime: 4 kHz deadline loop on the latest state (wall time)
    rate_hz: 4000.0           # realtime loop rate [Hz]
    spin_margin_us: 80.0      # realtime loop: sleep until this long before a deadline, then spin
    rt_priority: 0            # realtime loop thread SCHED_FIFO priority (0 = normal; FIFO starves a
                              # co-located simulated bridge on a 2-core machine)
    max_catch_up: 1           # realtime: missed periods caught up after a stall, then skipped
    fast_cdr: true            # raw /joint_states + pre-serialized /joint_command (controller_node/cdr.py)
    gains_file: ""            # another YAML with `gains`/`law` sections (top level or under
                              # controller.ros__parameters); empty: this file's / the parameters
    state_timeout_s: 0.05     # realtime: state older than this [s] at a tick while active -> damping (latched)
    lockstep_watchdog_s: 1.0  # lockstep: no state for this long [s, wall] while active -> damping
    lockstep_max_gap_s: 0.002 # lockstep: consecutive state stamps further apart [s] while running
                              # (the bridge stepped on its own after a command timeout) -> damping
    realtime_max_gap_s: 0.05  # realtime: the plan clock stepping forward more than this [s] from one
                              # tick to the next while armed/running/holding (stamps that jumped, a
                              # stalled loop) -> damping, instead of skipping that much of the plan
    diagnostics_rate_hz: 50.0 # /controller/state rate [Hz]
    auto_start: false         # start a plan as soon as one is accepted
    plan_source: service      # service (/controller/set_plan) | topic (/planner/trajectory, latched) | both
    require_plan_success: false  # reject plans whose solver report says success=false
    max_plan_duration_s: 30.0 # plan checks: longest accepted plan [s]
    max_grf_n: 200.0          # plan checks: largest accepted |GRF| control point per foot [N]
    switch_interval_us: 200.0 # Python GIL switch interval (sys.setswitchinterval): the state path /
                              # real-time loop gets the GIL back quickly from a plan build

    # Table 5: Cartesian impedance gains of each leg (foot relative to hip) per phase.
    # Swing legs track the Bezier swing trajectory with these gains. Stance legs use the stance
    # gains for the small stance impedance (law.stance_target: leg), its force capped at
    # law.stance_cap * |F_des| (15 %, paper §4).
    gains:
      double_stance: {front: {kp: 100.0, kd: 0.5}, hind: {kp: 100.0, kd: 0.5}}
      hind_stance:   {front: {kp: 500.0, kd: 4.0}, hind: {kp: 100.0, kd: 0.5}}
      aerial:        {front: {kp: 500.0, kd: 4.0}, hind: {kp: 500.0, kd: 4.0}}
      front_stance:  {front: {kp: 100.0, kd: 0.5}, hind: {kp: 500.0, kd: 4.0}}   # mirror of hind stance

    # Control-law options (docs/controller.md explains each; the defaults are the measured best
    # in MuJoCo, see test/unit/test_controller.py).
    law:
      stance_cap: 0.15          # stance impedance effort cap, fraction of |F_des| (paper §4; the jump's
                                # plans use task_law below)
      stance_target: momentum   # what the capped stance impedance regulates:
                                #   leg      - foot-hip vector from the plan nodes (the paper's form,
                                #              Table 5 stance gains)
                                #   com      - the closed-form planned CoM (Table 5 stance gains)
                                #   momentum - the closed-form CoM and angular momentum (mom_* gains)
      mom_kp: 100.0             # [N/m]   momentum target: CoM position gain
      mom_kd: 20.0              # [N s/m] CoM velocity gain
      landing_mom_kp: 100.0     # [N/m]   the same in the phases that begin with a touchdown
      landing_mom_kd: 20.0      # [N s/m]
      mom_kk: 80.0              # [1/s]   angular momentum gain
      mom_kth: 3.0              # [N m/rad] torso pitch gain toward the plan's node angle
      stance_cap_floor_n: 0.0   # [N] the cap is stance_cap |F_des| + this
      landing_cap: 0.5          # the cap in the phases that begin with a touchdown
      weight_calibration: false # true: scale every torque of the run by the weight the armed hold
                                # measured (a heavier robot, weaker motors: docs/controller.md)
      plan_frame: landing       # where the plan's positions are: absolute (as planned), start (moved
                                # onto the measured stance feet at the start), landing (and onto the
                                # feet that land after each flight: a landing short, a floor higher)
      stance_reach: true        # a stance leg whose foot is estimated in the air (a bounce after the
                                # touchdown) holds the plan's foot-hip vector with the aerial gains
                                # instead of pushing its planned force into the air
      feedback_replan: true     # re-plan the rest of the motion (with the parameter replan on)
      leg_compensation: inverse_dynamics  # carry the legs' own mass (16 % of the robot):
                                #   none | gravity | specific_force | inverse_dynamics (the legs'
                                #   joint-row inverse dynamics along the plan, precomputed)
      swing_frame: com          # swing-foot target: com (planned foot position relative to the CoM),
                                #   world (planned joints rotated by the planned torso angle),
                                #   torso (planned joints rotated by the measured torso angle)
      command_gains: true       # the airborne legs' impedance also as joint gains in the command,
                                # about the state it answers: the bridge (and a driver that runs
                                # the per-joint law) applies their stiffness and damping on every
                                # later state, so command latency does not delay them
      swing_clearance_m: 0.0    # > 0: swing-foot targets never below this height [m]
      damping_kd: 0.3           # [N m s/rad] damping mode (no plan, faults): tau = -kd dq
      hold_kp: 8.0              # [N m/rad] joint impedance holding the start posture while armed
      hold_kd: 0.2              # [N m s/rad]
      post_plan: balance        # after the plan: balance (contact-aware VMC) or joint (joint PD)
      bal_kp_x: 30.0            # [1/s^2] balance: CoM x stiffness per unit mass
      bal_kd_x: 8.0             # [1/s]
      bal_kp_z: 100.0           # [1/s^2]
      bal_kd_z: 14.0            # [1/s]
      bal_kp_pitch: 3.0         # [N m/rad]
      bal_kd_pitch: 0.25        # [N m s/rad]
      bal_mu: 0.6               # friction coefficient for clamping distributed GRFs
      landing_height_m: 0.13    # [m] CoM height a landing settles to
      landing_swing_kp: 500.0   # [N/m] legs still in the air after the plan (Table 5 aerial)
      landing_swing_kd: 4.0     # [N s/m]
      landing_blend_s: 0.25     # [s] airborne legs blend from the touchdown to the support vector
      landing_kp: 8.0           # [N m/rad] post_plan: joint only
      landing_kd: 0.25          # [N m s/rad]
      landing_ff_ramp_s: 0.03   # [s] post_plan: joint only
      landing_posture: initial  # post_plan: joint only ("initial" or a config/robot.yaml posture)
      contact_touch_height_m: 0.006   # contact estimate: a stopped foot within this of the ground reference is down [m]
      contact_loaded_height_m: 0.025  # contact estimate: a loaded foot within this of the ground reference is down [m]
      contact_release_m: 0.03   # contact estimate: a foot above this is in the air [m]
      contact_stop_speed_m_s: 0.25  # contact estimate: a foot slower than this has stopped [m/s]
      contact_load_n: 4.0       # contact estimate: a leg whose torques imply more vertical force is loaded [N]
      touchdown: event          # phase switch: event (detected touchdown starts the next phase) | time
      touchdown_early_s: 0.03   # event: earliest switch before the planned touchdown [s]
      touchdown_late_s: 0.03    # event: latest switch after the planned touchdown [s]

    # Law options for the plans of one task (the plan's `task` name), in place of the `law` ones:
    # `-p task_law.jump.stance_cap:=0.3` changes a listed one; a new task or option needs a
    # gains_file. Holding the take-off velocity of the motions planned through their landings
    # against a push or a torque error takes a larger correction than the paper's 15 % cap, and
    # stiffer CoM gains. The leap_land's landing phases (front stance, then double stance to rest)
    # take a larger share too (landing_cap 0.8): after a front foot that bounced or slid, with a
    # heavier robot or weaker motors, the legs must take out more downward momentum than the
    # plan's forces carry, and with half of the planned force the CoM sinks until the front knee
    # touches the floor (the jump lands shorter with it, so it keeps the default 0.5). The paper's
    # leap, whose plan ends at the front touchdown, lands only with the paper's cap
    # (docs/robustness.md has the measurements). Nor is that leap re-planned: it ends at the
    # touchdown still falling, and what follows is the post-plan law's, tuned on the
    # touchdown its plan reaches; a re-plan of its flight moves that touchdown (and so does a
    # take-off 0.4 % weaker: keep law.weight_calibration off for it).
    # The bound runs leap_land's law; its re-plan problems (the rest of thirteen phases) miss the
    # re-planner's time limit, so it is not re-planned.
    task_law:
      jump: {stance_cap: 0.35, mom_kp: 200.0, mom_kd: 40.0}
      leap_land: {stance_cap: 0.35, mom_kp: 200.0, mom_kd: 40.0, landing_cap: 0.8}
      bound: {stance_cap: 0.35, mom_kp: 200.0, mom_kd: 40.0, landing_cap: 0.8, feedback_replan: false}
      leap: {feedback_replan: false}
