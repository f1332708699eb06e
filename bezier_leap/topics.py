"""Names of the stack's ROS topics, services and actions, and their QoS, in one place (ROS-free).

Node names: ``planner``, ``controller``, ``hw_bridge``, ``recorder``. All names are absolute so
nodes started in any namespace-less way find each other; remap with ROS arguments as usual. The
QoS profiles are plain data (:class:`QosSpec`); :func:`node_kit.node.qos_profile` makes the rclpy
profile of one.
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class QosSpec:
    """A QoS profile as data: ``reliability`` ``reliable`` | ``best_effort``, ``durability``
    ``volatile`` | ``transient_local``, history keep-last of ``depth`` messages."""

    reliability: str
    durability: str
    depth: int


#: every state / sample: lossy and latest-first (rclpy's sensor-data profile)
SENSOR_DATA = QosSpec("best_effort", "volatile", 5)
#: the controller's joint command: only the newest matters
COMMAND = QosSpec("best_effort", "volatile", 1)
#: status and diagnostics, e-stop: delivered, not stored
RELIABLE = QosSpec("reliable", "volatile", 10)
#: the latest plan: delivered to late joiners too (latched)
LATCHED = QosSpec("reliable", "transient_local", 1)
#: subscriptions of /estop: best effort matches reliable and best-effort publishers alike
ESTOP_SUBSCRIPTION = QosSpec("best_effort", "volatile", 10)
#: /clock
CLOCK_QOS = QosSpec("best_effort", "volatile", 1)

# planner_node
PLAN_SERVICE = "/planner/plan"            # bezier_leap_msgs/srv/PlanTrajectory
PLAN_ACTION = "/planner/solve"            # bezier_leap_msgs/action/Plan (per-iteration feedback, cancel)
PLAN_TOPIC = "/planner/trajectory"        # bezier_leap_msgs/msg/Trajectory, reliable + transient local, depth 1
JOINT_TRAJECTORY_TOPIC = "/planner/joint_trajectory"  # trajectory_msgs/msg/JointTrajectory, latched like PLAN_TOPIC
REPLAN_SERVICE = "/planner/replan"        # bezier_leap_msgs/srv/Replan: the rest of a plan from a measured state

# controller_node
CONTROLLER_STATE = "/controller/state"    # bezier_leap_msgs/msg/ControllerState (diagnostics, ~50 Hz)
CONTROLLER_SET_PLAN = "/controller/set_plan"  # bezier_leap_msgs/srv/SetPlan
CONTROLLER_START = "/controller/start"    # std_srvs/srv/Trigger: start the loaded plan
JOINT_COMMAND = "/joint_command"          # bezier_leap_msgs/msg/JointCommand (controller -> bridge, every tick)

# hw_bridge
JOINT_STATES = "/joint_states"            # sensor_msgs/msg/JointState, sensor-data QoS, every step
GROUND_TRUTH = "/hw_bridge/ground_truth"  # bezier_leap_msgs/msg/GroundTruth (simulation only)
BRIDGE_STATUS = "/hw_bridge/status"       # bezier_leap_msgs/msg/BridgeStatus (~50 Hz and on change)
ESTOP_TOPIC = "/estop"                    # std_msgs/msg/Bool: true latches the e-stop; every message = heartbeat
ESTOP_SERVICE = "/hw_bridge/estop"        # std_srvs/srv/SetBool: true = engage, false = release (-> idle)
ARM_SERVICE = "/hw_bridge/arm"            # std_srvs/srv/Trigger: idle -> commands applied again
RESET_SERVICE = "/hw_bridge/reset"        # bezier_leap_msgs/srv/Reset
PAUSE_SERVICE = "/hw_bridge/pause"        # std_srvs/srv/SetBool
STEP_SERVICE = "/hw_bridge/step"          # bezier_leap_msgs/srv/Step
CLOCK = "/clock"                          # rosgraph_msgs/msg/Clock (simulation)

# every node
DIAGNOSTICS = "/diagnostics"              # diagnostic_msgs/msg/DiagnosticArray (each node, diagnostics_period_s)

# Joint names in sensor_msgs/JointState: the URDF joint names (bezier_leap.robot_description),
# torso base. The first three are the torso centre x, z [m] and the torso pitch q_tor [rad] (the
# boom encoders of the testbed); then front_hip = q_F1, front_knee = q_F2, hind_hip = q_H1,
# hind_knee = q_H2 [rad]. JointCommand arrays use the order of ACTUATED_JOINTS.
JOINT_STATE_NAMES = ("root_x", "root_z", "root_pitch", "front_hip", "front_knee", "hind_hip", "hind_knee")
ACTUATED_JOINTS = JOINT_STATE_NAMES[3:]

#: The QoS each topic is published with (subscribers use the same, or SENSOR_DATA for commands).
TOPIC_QOS: dict[str, QosSpec] = {
    PLAN_TOPIC: LATCHED,
    JOINT_TRAJECTORY_TOPIC: LATCHED,
    CONTROLLER_STATE: RELIABLE,
    JOINT_COMMAND: COMMAND,
    JOINT_STATES: SENSOR_DATA,
    GROUND_TRUTH: SENSOR_DATA,
    BRIDGE_STATUS: RELIABLE,
    ESTOP_TOPIC: RELIABLE,
    CLOCK: CLOCK_QOS,
    DIAGNOSTICS: RELIABLE,
}
