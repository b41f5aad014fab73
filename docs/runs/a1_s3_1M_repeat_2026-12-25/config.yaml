agent: 1
seed: 3
num_seeds: 1
total_steps: 1048576
num_envs: 512
updates_per_chunk: 8
checkpoint_every: 5
keep_checkpoints: 3
runs_dir: /tmp/repro
name: repro_a1_s3
resume: ''
init_from: ''
init_stage: 0
init_stream: 0
preset: cpu
progress: log
network:
  scan_groups:
  - 8
  - 3
  scan_channels:
  - 16
  - 32
  scan_features: 64
  scan_encoder: dense
  joint_features: 64
  lstm_size: 64
  head_size: 64
  initial_log_std: -0.5
  actor_init_scale: 0.01
  critic_init_scale: 1.0
  distance_scale: 10.0
ppo:
  rollout_steps: 64
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: 0.0003
  anneal_learning_rate: false
  adam_eps: 1.0e-05
  clip_epsilon: 0.22
  entropy_coef: 0.005
  value_coef: 0.22
  max_grad_norm: 0.5
  epochs: 3
  num_minibatches: 16
  normalize_advantages: true
  reward_scale: 0.1
curriculum:
  start_stage: 1
  advance_success: 0.8
  min_episodes: 200
  step_back: false
  step_back_success: 0.6
  refresh_levels: 2
env:
  agent: 1
  stage: 1
  episode_steps: 500
  pool_size: 64
  pool_seed: 0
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
  map:
    resolution: 0.1
    size: 200
    max_static: 32
    obstacle_radius_min: 0.2
    obstacle_radius_max: 0.6
    box_fraction: 0.5
    wall_thickness: 0.2
    door_width: 1.0
    max_walls: 3
    wall_jitter: 0.2
    room_min: 3.0
    mixed_room_fraction: 0.5
    spawn_margin: 0.15
    start_jitter: 0.45
    num_spawn_points: 64
    spawn_clearance: 0.5
    max_generation_attempts: 16
    num_clusters: 4
    cluster_margin: 0.2
  crowd:
    max_dynamic: 16
    radius_min: 0.2
    radius_max: 0.4
    relaxation_time: 0.5
    agent_strength: 2.0
    agent_range: 0.3
    wall_strength: 3.0
    wall_range: 0.2
    target_tolerance: 0.3
    stuck_steps: 100
    robot_clearance: 1.0
  plan:
    max_points: 600
    num_waypoints: 50
    waypoint_spacing: 5
    subgoal_lookahead: 2.0
    search_window: 64
    search_behind: 16
    replan_distance: 1.0
    replan_cells_per_step: 24
  reward:
    goal: 45.0
    collision: -50.0
    approach_closer: 0.8
    approach_farther: 0.6
    safe_distance: 0.345
    safe_distance_penalty: -1.25
    time_cost: 0.0
    follow_plan: 0.1
    follow_plan_distance: 0.5
    follow_plan_heading: true
    follow_plan_heading_points: 5
    approach_plan: 0.2
    approach_geodesic: false
    abrupt_turn: 0.001
    gate_near_obstacles: false
    gate_margin: 0.35
  stages:
    map_kind:
    - 0
    - 2
    - 0
    - 1
    - 0
    - 1
    - 0
    size:
    - 100
    - 150
    - 200
    - 200
    - 200
    - 200
    - 200
    known_static:
    - 0
    - 10
    - 10
    - 6
    - 10
    - 6
    - 8
    unknown_static:
    - 0
    - 0
    - 10
    - 6
    - 10
    - 7
    - 16
    dynamic:
    - 0
    - 0
    - 0
    - 0
    - 10
    - 13
    - 16
    dynamic_speed_min:
    - 0.3
    - 0.3
    - 0.3
    - 0.3
    - 0.3
    - 0.3
    - 0.3
    dynamic_speed_max:
    - 0.6
    - 0.6
    - 0.6
    - 0.6
    - 0.6
    - 0.6
    - 0.6
    goal_distance_min:
    - 2.0
    - 3.0
    - 4.0
    - 4.0
    - 4.0
    - 4.0
    - 4.0
    goal_distance_max:
    - 7.0
    - 11.0
    - 15.0
    - 15.0
    - 15.0
    - 15.0
    - 15.0
    cluster_spread:
    - 0.0
    - 0.0
    - 0.0
    - 0.0
    - 0.0
    - 0.0
    - 0.0
