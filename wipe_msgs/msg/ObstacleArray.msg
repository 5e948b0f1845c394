std_msgs/Header header
ObstacleBox[] boxes
