# Bytes the recorder received on a key and could not decode, kept as they came (the recording's
# raw/<key> channel): nothing received is lost in the export.
std_msgs/Header header                       # stamp: wall time the recorder received it (UTC); frame_id: empty
string key                                   # the Zenoh key expression it came on
uint8[] data                                 # the payload, byte for byte
