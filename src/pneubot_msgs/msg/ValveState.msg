# What the valves were given this cycle (after the safety module and clamping).
std_msgs/Header header
string[] name             # joint names
float64[] commanded       # V, control voltage requested (before clamping)
float64[] applied         # V, control voltage applied to the valve pair
float64[] pressure_1      # Pa, absolute pressure in chamber 1 (extend side)
float64[] pressure_2      # Pa, absolute pressure in chamber 2 (retract side)
bool[] saturated          # true where the command was clamped to the valve range
uint64 saturation_count   # commands clamped since start (all joints)
uint64 refused_count      # commands refused (malformed, stale, out of order) since start
