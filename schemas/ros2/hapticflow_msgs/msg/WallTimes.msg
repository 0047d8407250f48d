# The wall-clock times of a message computed from a tracker frame (schemas/messages.py, Derived):
# the per-hop latency. Seconds since the Unix epoch (time.time() on the machine that wrote each).
float64 frame_wall       # wall time the source tracker frame was published, s
float64 recv_wall        # wall time this stage received the input it answers, s
float64 pub_wall         # wall time this message was published, s
