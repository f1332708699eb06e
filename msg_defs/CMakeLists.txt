cmake_minimum_required(VERSION 3.16)
project(bezier_leap_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(action_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/BezierCurve.msg"
  "msg/FootForce.msg"
  "msg/ContactPhase.msg"
  "msg/SolverReport.msg"
  "msg/Trajectory.msg"
  "msg/JointCommand.msg"
  "msg/ControllerState.msg"
  "msg/BridgeStatus.msg"
  "msg/GroundTruth.msg"
  "srv/PlanTrajectory.srv"
  "srv/SetPlan.srv"
  "srv/Reset.srv"
  "srv/Step.srv"
  "srv/Replan.srv"
  "action/Plan.action"
  DEPENDENCIES std_msgs builtin_interfaces action_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
