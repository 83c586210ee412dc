"""pneubot_description: the robot model (URDF, kinematics, gravity, linkage), ROS-free.

``node_support`` is the one ROS-side module: the glue the node packages share.
"""
