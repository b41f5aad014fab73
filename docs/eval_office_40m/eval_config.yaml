max_steps: 600
max_collisions: 0
clearance_reach: 5.0
map_dynamic: 5
map_goal_distance_min: 8.0
map_goal_distance_max: 20.0
episodes: 150
merged_from:
- eval_office_agents
- eval_office_agents4_6
- eval_office_classic
