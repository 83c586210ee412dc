# The safety module's latched state (published latched, TRANSIENT_LOCAL).
uint8 NOT_STARTED=0
uint8 OK=1
uint8 PROTECTIVE_STOP=2
std_msgs/Header header
uint8 state               # one of the constants above
string reason             # why: e.g. "no valve command for 62 ms", "joint demand stale"
string source             # what raised it: node or subsystem name
