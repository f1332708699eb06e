"""hw_bridge: the bridge between the controller and a driver (MuJoCo or a real motor driver).

ROS-free layers (importable without rclpy):

* :mod:`hw_bridge.drivers` — the :class:`~hw_bridge.drivers.base.Driver` interface and the
  drivers: ``mujoco`` (:mod:`~hw_bridge.drivers.mujoco_driver`) and ``udp``
  (:mod:`~hw_bridge.drivers.udp_driver`, the host side of :mod:`hw_bridge.protocol`).
* :mod:`hw_bridge.safety` — command validation, torque clamp, joint-limit guard, timeout,
  e-stop and fault handling, composed by :class:`~hw_bridge.safety.Supervisor`.
* :mod:`hw_bridge.lockstep` — :class:`~hw_bridge.lockstep.LockstepSim`, the in-process fast path.
* :mod:`hw_bridge.protocol` — the binary UDP wire protocol (docs/wire_protocol.md);
  :mod:`hw_bridge.driver_sim` serves it backed by MuJoCo (console script
  ``bezier_leap_driver_sim``).
* :mod:`hw_bridge.config` — the bridge parameters (``config/bridge.yaml``) with their ranges.
* :mod:`hw_bridge.bench` — ``bench_loop()`` (lockstep steps/s across processes and in process).

:mod:`hw_bridge.node` is the only module that imports rclpy and the generated messages.
"""
