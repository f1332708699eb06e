"""node_kit: the plumbing the stack's nodes share — parameter tables (:mod:`node_kit.params`,
ROS-free) and their declaration, QoS profiles and the run/stop helpers (:mod:`node_kit.node`)."""
