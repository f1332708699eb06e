"""bezier_leap: the ROS-free core (Bézier calculus, robot model, plan, CDR, bags, plots, topic
names) and, in :mod:`bezier_leap.cli`, the command line that drives the node packages."""
