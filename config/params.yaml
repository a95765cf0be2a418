# te_planner parameters, each at its default.
# Start with:  .venv/bin/te_planner --ros-args --params-file config/params.yaml
# Array parameters that are commented out are "unset": their values come from the model.
te_planner:
  ros__parameters:
    # URDF XML of the robot. Empty: urdf_file; both empty: the built-in two-link arm of
    # Shiller (1994) Table 1 (joints joint1, joint2; torque limits 40, 20 N m; horizontal).
    robot_description: ""
    # Path of a URDF file, used when robot_description is empty. (read-only)
    urdf_file: ""
    # Gravity on or off. Unset: on for a URDF, off for the built-in arm.
    # gravity: true
    # Torque limits [N m], one per model joint, in model order; override the URDF's.
    # torque_limits: [40.0, 20.0]
    # Joint velocity limits [rad/s], one per model joint; override the URDF's.
    # velocity_limits: [100.0, 100.0]
    # Positions [rad] for joints a request does not name, one per model joint.
    # hold_positions: [0.0, 0.0]
    # eps of J = t_f + eps^2 * integral(tau^T tau) dt, for requests with epsilon < 0.
    # 0 is time-optimal (TOPP-RA). Range [0, 100].
    epsilon: 0.1
    # Method for requests with an empty method: pmp, direct or toppra.
    method: "pmp"
    # Intervals of the path grid (TOPP-RA, direct, path-dynamics splines). Range [20, 20000].
    grid_points: 1000
    # RK4 steps of the PMP integration over the whole motion. Range [100, 200000].
    pmp_steps: 2000
    # Period [s] between output trajectory points (plus one exactly at the end).
    sample_period: 0.01
    # Fill effort on ~/trajectory; set false for a position-controlled
    # joint_trajectory_controller (it rejects non-empty effort).
    fill_effort: true
    # Time budget [s] of one plan; 0 means none.
    planning_timeout: 10.0
    # Most waypoints accepted in one request.
    max_waypoints: 1000
    # Most points of one answer: a longer motion at sample_period is refused before it is
    # sampled (the message gives the motion time and what to change).
    max_trajectory_points: 100000
    # Weights of each model joint in the energy, J = t_f + eps^2 integral(tau^T diag(w) tau) dt.
    # energy_weights: [1.0, 1.0]
    # For topic plans: f >= 1 plans the optimum taking f x the time-optimal time (its eps is
    # found); 0: epsilon decides.
    time_factor: 0.0
