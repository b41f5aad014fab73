planners: runs/a6_s0_8M/checkpoints/240,runs/a6_s0_8M_s7out/checkpoints/272,runs/a6_s0_8M_s7out/checkpoints/304,runs/a6_s0_8M_s7out/checkpoints/336,runs/a6_s0_8M_s7out/checkpoints/368,runs/a6_s0_8M_s7out/checkpoints/400,runs/a6_s0_8M_s7out/checkpoints/432,runs/a6_s0_8M_s7out/checkpoints/464,runs/a6_s0_8M_s7out/checkpoints/496,runs/a6_s0_8M_s7mix/checkpoints/272,runs/a6_s0_8M_s7mix/checkpoints/304,runs/a6_s0_8M_s7mix/checkpoints/336,runs/a6_s0_8M_s7mix/checkpoints/368,runs/a6_s0_8M_s7mix/checkpoints/400,runs/a6_s0_8M_s7mix/checkpoints/432,runs/a6_s0_8M_s7mix/checkpoints/464,runs/a6_s0_8M_s7mix/checkpoints/496
scenarios: all
map_dynamic: 5
map_goal_distance_min: 3.0
map_goal_distance_max: 10.0
episodes: 150
max_steps: 600
max_collisions: 0
clearance_reach: 5.0
out: docs/eval_checkpoints_agent6_seed0_8M_to_16M_stage7_map_kind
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
