# The predicted hand at session_stamp + horizon_s, one per tracker frame, and the goal belief
# (hri/<cell>/predictor/hand, schema HandPrediction/2). Metres, robot base frame.
std_msgs/Header header                       # stamp: wall time it was published (UTC); frame_id: robot base frame
Lineage lineage                              # cell, seq, session time and seq of the frame it predicts from
WallTimes wall                               # frame, receipt and publication wall times, s
string model                                 # the predictor's model (cgp, egp, basic, holrd, cv, none ...)
bool valid                                   # false while the window is too short to fit (mean = the last hand)
geometry_msgs/Point mean                     # the predicted hand, m
geometry_msgs/Vector3 variance               # its predictive variance per axis, m^2
float64 window_s                             # the sliding window fitted, s
float64 horizon_s                            # how far ahead it predicts, s
float64 fit_ms                               # time the fit took, ms
string[] hyperparameter_names                # the fitted hyperparameters' names
float64[] hyperparameter_values              # and their values, in the same order
bool has_goal                                # false: the predictor keeps no goal belief (goal is empty)
GoalBelief goal                              # P(each interaction point is the hand's goal)
