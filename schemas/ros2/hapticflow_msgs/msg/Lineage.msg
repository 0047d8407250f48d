# The header every hapticflow message carries (schemas/messages.py, Message): where it comes from
# and which tracker frame it answers.
string cell              # the cell: one person with one robot (hri/<cell>/...)
uint64 seq               # per publisher, strictly increasing
float64 session_stamp    # session time of the source tracker frame, s (the pipeline's clock; not wall time)
uint64 frame_seq         # seq of the source tracker frame (lineage; a frame's own seq)
