# The point the robot should go to for one frame (hri/<cell>/selector/target, schema TargetDecision/3).
# Metres, robot base frame.
std_msgs/Header header                       # stamp: wall time it was published (UTC); frame_id: robot base frame
Lineage lineage                              # cell, seq, session time and seq of the frame it decides for
WallTimes wall                               # frame, receipt and publication wall times, s
string strategy                              # the selector's strategy (STA ... STG, ORC)
int64 point                                  # the decided scene point's id
string kind                                  # "interaction" or "safe"
string rule                                  # why: nn, gp, gaze, safe, belief, hold, oracle
bool has_position                            # false: the scene the export or adapter read lacks the point
geometry_msgs/Point position                 # the decided point's position from the scene, m
geometry_msgs/Point hand_used                # the hand the decision used, m
bool has_head_used                           # false: no head position
geometry_msgs/Point head_used                # the frame's head position (the executor's online speed limit), m
bool fallback                                # decided without the strategy's full input
string fallback_reason                       # why ("": not a fallback)
