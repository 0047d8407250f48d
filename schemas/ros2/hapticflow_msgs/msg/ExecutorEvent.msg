# A segment's start, an arrival, a hold, a resume or a protective stop (hri/<cell>/executor/event,
# schema ExecutorEvent/1). A segment_start whose path the trajectory library has is also on
# .../segments (trajectory_msgs/JointTrajectory).
int64 NO_POINT=-1                            # point_from, point_to: none (point_from: started between points)
std_msgs/Header header                       # stamp: wall time it was published (UTC); frame_id: robot base frame
Lineage lineage                              # cell, seq, session time and seq of the frame whose target it answers
WallTimes wall                               # frame, receipt and publication wall times, s
string event                                 # segment_start, arrived, hold, resume or protective_stop
int64 point_from                             # the segment's first point (NO_POINT: none, or between points)
int64 point_to                               # the segment's last point (NO_POINT: none)
string detail                                # free text ("preempts 2->11", "no target for 0.6 s" ...)
float64 at_stamp                             # session time it happened in the control loop, s (NaN: not given)
int64[] via                                  # safe points a starting segment passes through (library route)
