planners: runs/a1_s3_8M/checkpoints/248,runs/a1_s3_8M_12M/checkpoints/272,runs/a1_s3_8M_12M/checkpoints/296,runs/a1_s3_8M_12M/checkpoints/320,runs/a1_s3_8M_12M/checkpoints/344,runs/a1_s3_8M_12M/checkpoints/368,runs/a1_s3_8M_s7mixed/checkpoints/272,runs/a1_s3_8M_s7mixed/checkpoints/296,runs/a1_s3_8M_s7mixed/checkpoints/320,runs/a1_s3_8M_s7mixed/checkpoints/344,runs/a1_s3_8M_s7mixed/checkpoints/368
scenarios: all
map_dynamic: 5
map_goal_distance_min: 3.0
map_goal_distance_max: 10.0
episodes: 150
max_steps: 600
max_collisions: 0
clearance_reach: 5.0
out: docs/eval_12M_stage7_map_kind_agent1_seed3
overwrite: false
progress: auto
env:
  robot:
    radius: 0.3
    v_min: 0.0
    v_max: 1.0
    omega_max: 2.0
    dt: 0.1
    goal_radius: 0.3
    clearance_range: 0.4
  laser:
    num_beams: 360
    max_range: 3.5
    max_march_iters: 48
  plan:
    max_points: 600
    num_waypoints: 50
    waypoint_spacing: 5
    subgoal_lookahead: 2.0
    search_window: 64
    search_behind: 16
    replan_distance: 1.0
    replan_cells_per_step: 24
straight_turn_rad: 0.001
