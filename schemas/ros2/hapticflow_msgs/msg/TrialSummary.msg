# What the recorder saw of one trial, with the paper's metrics (hri/<cell>/recorder/trial, schema
# TrialSummary/3). Times from the trial's start, s; NaN: not reached or not given. The whole
# summary, every field, is also in json.
int64 NO_POINT=-1                            # from_point, to_point, final_point: not known
std_msgs/Header header                       # stamp: wall time it was published (UTC); frame_id: robot base frame
Lineage lineage                              # cell, seq, session time of the trial's last frame
string session                               # id of the session
uint64 trial                                 # index of the trial within the session
int64 from_point                             # scene point the hand starts at (NO_POINT: not known)
int64 to_point                               # scene point the hand goes to (NO_POINT: not known)
uint64 frames                                # frames the recorder saw
uint64 frames_announced                      # frames the tracker bridge said it published
float64 duration_s                           # the trial's duration, s
string recording                             # the recording it was written to ("": none)
bool has_metrics                             # false: the trial had no decisions (the metrics below are NaN)
string strategy                              # the selector's strategy ("": not given)
int64 final_point                            # the trial's final point (NO_POINT: no metrics)
float64 td                                   # Td: the strategy settles on the final point, s
float64 tr                                   # Tr: the robot arrives at the final point to stay, s
float64 dr                                   # Dr: the prop's path length from the start to Tr (or the end), m
uint64 spd                                   # SPd: distinct safe points the strategy detected
uint64 spr                                   # SPr: distinct safe points the robot passed through
float64 dh                                   # Dh: mean prop to human-sphere distance, start to Tr (or the end), m
float64 min_clearance_m                      # smallest prop to human-sphere distance, m
float64 wait_s                               # the person's wait: Tr minus the hand's arrival, s (negative: the prop was first)
string json                                  # the whole TrialSummary as JSON (schemas/jsonschema/TrialSummary.schema.json)
