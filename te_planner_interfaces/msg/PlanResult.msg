# Outcome of one plan, published on ~/result for every plan (failures too).
std_msgs/Header header
bool success
string message
trajectory_msgs/JointTrajectory trajectory
float64 motion_time
float64 energy
float64 cost
float64 time_optimal_time
float64 epsilon
string method
float64 planning_time
