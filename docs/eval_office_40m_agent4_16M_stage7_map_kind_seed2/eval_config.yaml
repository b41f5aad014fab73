planners: runs/a4_s2_v19_16M,runs/a4_s2_v19_s7mixed
scenarios: map:maps/office.yaml
map_dynamic: 5
map_goal_distance_min: 8.0
map_goal_distance_max: 20.0
episodes: 150
max_steps: 600
max_collisions: 0
clearance_reach: 5.0
out: docs/eval_office_40m_agent4_16M_stage7_map_kind_seed2
overwrite: false
progress: auto
straight_turn_rad: 0.001
map_sha256:
  map_office: a780f10f5896662510cab1ff5823b854950efd57607b8bee0261736f297a79fd
