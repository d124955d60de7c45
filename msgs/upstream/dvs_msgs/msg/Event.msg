# One DVS event (uzh-rpg/rpg_dvs_ros, ROS 2 port).
uint16 x
uint16 y
builtin_interfaces/Time ts
bool polarity
