# One wipe in the table frame (paper Sec. IV-B): start point (m), direction (rad) and length (m).
float64 x
float64 y
float64 theta
float64 length
