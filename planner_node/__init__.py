"""planner_node: the trajectory optimizer (ROS-free core) and its ROS node (node.py)."""
