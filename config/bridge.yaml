# hw_bridge parameters (a ROS 2 parameters file: also usable with --ros-args --params-file).
# hw_bridge loads this file by default; command-line parameters (-p name:=value) override it.
# Names, ranges and meanings: hw_bridge/params.py (PARAMS). Torque limit and joint ranges come
# from config/robot.yaml unless torque_limit > 0 here.
hw_bridge:
  ros__parameters:
    driver: mujoco              # mujoco | udp
    mode: lockstep              # lockstep (sim time, one step per command) | realtime (wall pace)
    command_timeout_s: 0.25     # [s] wall time without a valid command -> damping
    lockstep_resend_s: 0.005    # [s] re-publish the current state if unanswered this long
    kd_safe: 0.5                # [N m s/rad] damping gain: the crouched robot sinks to its belly in
                                # ~0.15 s at <= 0.4 m/s (0.05 drops it at ~1.1 m/s)
    initial_posture: crouch
    hold_until_first_command: true
    ground_truth_every: 10      # steps (400 Hz at 0.25 ms); 0 = off. udp: the driver simulator's rate
                                # (bezier_leap_driver_sim --ground-truth-every, default 10); > 0 enables it
    status_rate_hz: 50.0
    publish_clock: true
    torque_limit: 0.0           # 0 = config/robot.yaml joints.torque_limit (10 N m)
    joint_limit_margin: 0.03    # [rad]
    joint_limit_kp: 30.0        # [N m/rad]
    joint_limit_kd: 0.3         # [N m s/rad]
    kp_max: 1000.0              # [N m/rad]
    kd_max: 10.0                # [N m s/rad]
    udp_host: 127.0.0.1         # udp driver: the motor driver (bezier_leap_driver_sim listens on 127.0.0.1)
    udp_port: 47100
    udp_local_port: 0
    udp_connect_timeout_s: 5.0  # [s] give up at start-up if the driver does not answer
    driver_timeout_s: 0.1       # [s] no packet from the driver -> fault + damping
