# One control voltage per joint, computed from sample header.stamp (the stamp rule).
std_msgs/Header header
string[] name             # joint names, e.g. joint1, joint2, joint3
float64[] voltage         # V, control voltage u per joint (valve pair: V_eq + u, V_eq - u)
float64[] demand_age      # s, age of the joint demand the servo used for each joint
