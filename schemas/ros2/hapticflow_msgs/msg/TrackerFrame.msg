# One tracker sample, the pipeline's clock (hri/<cell>/tracker/frame, schema TrackerFrame/1).
# Positions in metres, directions as unit vectors, in the robot base frame header.frame_id names
# (UR `base`, z up). An optional field that is absent has its has_* flag false and zeros.
std_msgs/Header header                       # stamp: wall time the frame was published (UTC); frame_id: robot base frame
Lineage lineage                              # cell, seq, session time; frame_seq == seq for a frame
string session                               # id of the recorded or live session
uint64 trial                                 # index of the trial within the session
geometry_msgs/Point hand                     # the tracked hand, m
bool has_hand_velocity                       # false: the tracker gave no hand velocity
geometry_msgs/Vector3 hand_velocity          # the hand's velocity, m/s
bool has_head_position                       # false: no head position
geometry_msgs/Point head_position            # the head, m
bool has_head_orientation                    # false: no head orientation (identity below)
geometry_msgs/Quaternion head_orientation    # the head's orientation, quaternion x, y, z, w
bool has_gaze_direction                      # false: no gaze
geometry_msgs/Vector3 gaze_direction         # the gaze ray's direction, unit vector
