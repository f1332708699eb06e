"""recorder: the bag recorder node (``recorder`` executable, ``bezier_leap record``).

The node subscribes raw to the stack's topics and writes a rosbag2-compatible MCAP bag through
:class:`bezier_leap.bag.BagWriter` on a writer thread. Only ``recorder/node.py`` imports rclpy.
"""
