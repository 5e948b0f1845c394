# An oriented box obstacle; the trajectory optimizer turns it into the polytope {p : A(p - c) <= b}.
string id
# Box centre and orientation.
geometry_msgs/Pose pose
# Full edge lengths along the box's own x, y, z axes (m).
geometry_msgs/Vector3 size
