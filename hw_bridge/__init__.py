"""hw_bridge: the bridge between the controller and a driver (MuJoCo or a real motor driver).

The drivers, the command guard and the in-process lockstep loop are the core's
(:mod:`bezier_leap.sim`); this package adds the bridge around them:

* :mod:`hw_bridge.loop` — the bridge's loop without ROS (lockstep answers, pacing, faults, pause,
  reset) and :func:`~hw_bridge.loop.make_driver`.
* :mod:`hw_bridge.node` — its ROS 2 node (the console script ``hw_bridge``).
* :mod:`hw_bridge.params` — the bridge parameters (``config/bridge.yaml``) with their ranges.
* :mod:`hw_bridge.protocol` — the binary UDP wire protocol v3 (``docs/wire_protocol.md``);
  :mod:`hw_bridge.udp_driver` is its host side (with the state checks of
  :mod:`hw_bridge.state_check`), :mod:`hw_bridge.driver_link` the driver's session rules,
  :mod:`hw_bridge.driver_sim` serves it backed by MuJoCo (console script
  ``bezier_leap_driver_sim``), :mod:`hw_bridge.link_key` handles the pre-shared key files.
* :mod:`hw_bridge.bench` — the loop benchmark; :mod:`hw_bridge.bench_peer.node` its controller peer.

Only the ``node.py`` modules import rclpy and the generated messages.
"""
