# BenchMARL task config for mlccst_env (Hydra route: conf/task/mlccst/los_coordination.yaml;
# see docs/ecosystem.md). Every key is a keyword of make_pettingzoo_env in
# docs/examples/benchmarl_mlccst.py; max_cycles is also BenchMARL's evaluation rollout length.
max_cycles: 300
num_robots: 8
scenario: paper
shield: mlccst      # mlccst | fixed | mccst | none, or null for the raw env
