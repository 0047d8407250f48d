# P(the hand goes to each interaction point), and that it does not reach at all (schemas/messages.py, GoalBelief).
int64 NO_POINT=-1                            # origin: not known
int64[] points                               # interaction point ids of the scene
float64[] probabilities                      # P(goal = points[i]), each in [0, 1]
float64 not_reaching                         # P(the hand rests or wanders); with probabilities sums to 1
int64 origin                                 # the point the hand last rested at (NO_POINT: none)
