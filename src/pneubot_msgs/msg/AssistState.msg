# The assistance-as-needed layer (pneubot_assist) after its last update, published latched.
# Task frame: x vertical up, y horizontal reach. One update per completed movement of the therapy reference.
std_msgs/Header header
bool enabled                 # true while the adaptation runs (parameter enabled of pneubot_assist)
float64[2] stiffness         # N/m, K for task x, y: what the adaptation holds (asked of pneubot_admittance)
float64[2] error             # m, tracking error per task axis the last update used (RMS over the movement)
uint32 movement_count        # movements completed since the adaptation was last enabled
string reason                # why: "movement 7: x error 8.1 mm > deadband 3 mm: K 120 -> 125.4 N/m", "disabled"
