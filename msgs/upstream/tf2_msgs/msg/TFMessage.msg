# A list of transforms (tf2, /tf and /tf_static).
geometry_msgs/TransformStamped[] transforms
