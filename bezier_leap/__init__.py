"""bezier_leap: shared ROS-free core (Bezier algebra, robot model, plan data type)."""
