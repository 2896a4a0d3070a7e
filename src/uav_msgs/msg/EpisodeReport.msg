# Summary of one finished episode, published by the agent.

uint8 MESSAGE_VERSION=1

# end reasons
uint8 END_NONE=0
uint8 END_COLLISION=1
uint8 END_TOO_FAR=2
uint8 END_OUTSIDE_ARENA=3
uint8 END_TIME_LIMIT=4
uint8 END_OBSERVATION_TIMEOUT=5

# stamp = stamp of the episode's last observation [sim time]; frame_id world
std_msgs/Header header
# episode counter of the sim [1]
uint32 episode_id
# control steps taken [1] [@range 0, 2^32-1]
uint32 steps
# undiscounted sum of rewards (thesis eq. 4.3) [1]
float32 episode_return
# one of END_* above
uint8 end_reason
# true if the episode ended in a terminal state (collision, too far, outside arena) [bool]
bool terminated
# true if the episode was cut by the time limit or a timeout (bootstrapped) [bool]
bool truncated
# path length flown [m] [@range 0, inf)
float32 travelled_path
# straight-line distance from start to target [m] [@range 0, inf)
float32 shortest_path
# distance to target at the last step [m] [@range 0, inf)
float32 final_error
# mean distance to target over the episode [m] [@range 0, inf)
float32 mean_distance
# scenario of the episode (SC0..SC3) [string]
string scenario
