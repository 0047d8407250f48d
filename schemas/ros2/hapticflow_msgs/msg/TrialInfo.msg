# The start or end of a trial (hri/<cell>/tracker/trial, schema TrialInfo/1).
int64 NO_POINT=-1                            # from_point or to_point: not known
std_msgs/Header header                       # stamp: wall time it was published (UTC); frame_id: robot base frame
Lineage lineage                              # cell, seq, session time of the trial's first (start) or last (end) frame
string phase                                 # "start" or "end"
string session                               # id of the recorded or live session
uint64 trial                                 # index of the trial within the session
int64 from_point                             # scene point the hand starts at (NO_POINT: not known)
int64 to_point                               # scene point the hand goes to (NO_POINT: not known)
string participant                           # participant id ("": not given)
string source                                # where the motion comes from ("": not given)
uint64 frames                                # frames published in the trial (on "end"; 0 on "start")
