"""``bezier_leap demo``: plan the leap, execute it through the three nodes in MuJoCo, summarize.

* :mod:`bezier_leap.demo.summary` — the ROS-free summary (planned vs achieved distance, CoM
  tracking, falls, peak torques);
* :mod:`bezier_leap.demo.node` — the orchestration: starts planner_node, hw_bridge, controller_node
  (and the recorder when it exists) as separate processes, and the client node ``demo``.
"""
