# A packet of events in a compact binary encoding (ros-event-camera/event_camera_msgs).
std_msgs/Header header
uint32 height
uint32 width
uint64 seq        # packet sequence number: gaps mean lost packets
uint64 time_base  # mono: sensor time of dt = 0, ns; evt3: unused (time is in the stream)
string encoding   # "evt3" or "mono"
bool is_bigendian
uint8[] events
