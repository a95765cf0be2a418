"""
te_planner: time-energy optimal trajectories along geometric joint paths.

The algorithm core (model, path, path_dynamics, baseline, pmp, direct,
sampling, planner) imports neither rclpy nor matplotlib; node is the ROS 2
adapter.
"""
