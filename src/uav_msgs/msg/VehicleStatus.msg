# Episode bookkeeping of the world for one control step. No reward: the agent computes that.

uint8 MESSAGE_VERSION=1

# stamp = control step [sim time]; frame_id world
std_msgs/Header header
# episode counter since the sim started, first episode 1 [1] [@range 1, 2^32-1]
uint32 episode_id
# control steps since the episode's reset, 0 for the first observation [1]
uint32 step
# true if the vehicle touches any other body this step [bool]
bool collision
# name of the body hit (e.g. pipe_2, person_4, floor), empty if none [string]
string collision_with
# true while the vehicle is inside the arena's flight limit (corner rods, height) [bool]
bool inside_arena
# Euclidean distance from the vehicle to the target [m] [@range 0, inf)
float32 distance_to_target
# PWM values clipped to [0, 100] since the sim started [1]
uint32 clipped_commands
# name of the scenario loaded (SC0, SC1, SC2, SC3) [string]
string scenario
