"""The one way to step the robot (ROS-free): drivers, the command guard and the lockstep loop.

* :mod:`bezier_leap.sim.driver` — the :class:`~bezier_leap.sim.driver.Driver` interface, the
  state (:class:`~bezier_leap.sim.driver.RobotState`) and ground truth
  (:class:`~bezier_leap.sim.driver.SimTruth`) it reports.
* :mod:`bezier_leap.sim.mujoco_driver` — the MuJoCo driver.
* :mod:`bezier_leap.sim.command_guard` — from a joint command to safe torques.
* :mod:`bezier_leap.sim.lockstep` — :class:`~bezier_leap.sim.lockstep.LockstepSim`: a driver and
  the guard in one process, stepped by direct calls.

The bridge node, the controller's offline loop and the tests all step the robot through these.
See ``docs/simulation.md``.
"""
