planners: teb_1trial,teb
scenarios: map:/work/diag/s33/maps/office.yaml
map_dynamic: 5
map_goal_distance_min: 8.0
map_goal_distance_max: 20.0
episodes: 150
max_steps: 600
max_collisions: 0
clearance_reach: 5.0
out: /work/diag/s33/eval_office_teb
overwrite: false
progress: log
straight_turn_rad: 0.001
map_sha256:
  map_office: a780f10f5896662510cab1ff5823b854950efd57607b8bee0261736f297a79fd
