"""Classic local planners for the evaluation: DWA (ROS semantics), MPPI (sampling MPC), TEB-like.

Each sees only what a real one sees: the known map and the global plan (from the environment state:
`state.plan`, the level's known grid), the robot's pose and velocity (odometry), and the current laser
scan as the local obstacle layer. None reads the unknown obstacles or the crowd directly.
"""
