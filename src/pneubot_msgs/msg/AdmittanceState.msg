# The admittance filter's view of sample header.stamp. Task frame: x vertical up, y horizontal reach (m).
std_msgs/Header header
geometry_msgs/Point reference        # m, therapy reference (task frame, z unused)
geometry_msgs/Point offset           # m, impedance offset x_i (task frame)
geometry_msgs/Point commanded        # m, reference + offset after workspace limiting
geometry_msgs/Point measured         # m, measured end-point from joint angles
geometry_msgs/Vector3 force_task     # N, conditioned force in the task frame (tared)
geometry_msgs/Vector3 force_base     # N, force in base_link
float64[2] stiffness                 # N/m, K for task x, y
float64[2] damping                   # N.s/m, C for task x, y
float64[2] mass                      # kg, M for task x, y
bool workspace_limited               # true while the demand is held at the nearest reachable point
bool reference_stale                 # true when no therapy reference arrived for a while (holding)
bool wrench_stale                    # true when the wrench stopped (nothing new is published)
bool tared                           # true once a tare has been taken
string note                          # human-readable status
uint32 refused_count                 # joint_states, ft_sensor/wrench and therapy/reference messages refused since start (each also logged, throttled)
