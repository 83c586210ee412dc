# Every term of the joint servo, per joint, for sample header.stamp.
uint8 CONTROLLER_PID=0
uint8 CONTROLLER_POLE_PLACEMENT=1
std_msgs/Header header
uint8 controller          # CONTROLLER_* constant
string[] name             # joint names
float64[] demand          # rad, joint demand used (after joint-limit clamping)
float64[] measured        # rad, measured joint angle
float64[] error           # rad, demand - measured
float64[] velocity_estimate  # rad/s, filtered derivative of the measured angle (an estimate)
float64[] feedback        # V, feedback controller output U_des (torque-linear units)
float64[] feedforward     # V, feed-forward term opposing tau_ex (torque-linear units)
float64[] output_unsaturated  # V, U_act after the linearising element, before saturation
float64[] output          # V, U_act after saturation (what the valve command carries)
float64[] demand_age      # s, age of the joint demand used
bool[] demand_clamped     # true where the demand was clamped to the joint limits
bool[] linearise_clamped  # true where the linearising element hit its guard
uint32 refused_count                 # joint_states and joint_demand messages refused since start (each also logged, throttled)
