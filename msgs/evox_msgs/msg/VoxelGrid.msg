# A dense occupancy grid reconstructed by evox from one event scan (one turntable revolution).
std_msgs/Header header            # stamp = end of the scan; frame_id from config
uint64 scan_seq                   # 0, 1, 2 ... per input stream
builtin_interfaces/Time scan_start
builtin_interfaces/Time scan_end
uint32 size_x
uint32 size_y
uint32 size_z
float32 voxel_size                # edge length of one voxel, in the units of origin
geometry_msgs/Point origin        # corner of voxel (0,0,0)
float32 threshold                 # binarisation threshold used for occupancy
uint8[] occupancy                 # 0/1 per voxel, C order of [x][y][z]: index = (x*size_y + y)*size_z + z
float32[] probability             # sigmoid of the logits, same order; may be empty
string model                      # model name/version that produced it
# The part of the sensor the scan's frames showed, pixels: columns crop_x .. crop_x + crop_width,
# rows crop_y .. crop_y + crop_height (object-centred input moves it from scan to scan, and it may
# reach past the sensor's edges; all 0 = unknown).
int32 crop_x
int32 crop_y
uint32 crop_width
uint32 crop_height
