"""pneubot_description: the robot model (URDF, kinematics, gravity, linkage), ROS-free."""
