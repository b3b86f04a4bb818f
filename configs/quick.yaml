# The paper's schedule scaled down so every phase runs in a few minutes on 2 CPU cores:
# the same tasks, visits, rollout shape and optimiser; about 1/1000 of the env steps, and
# evaluations of 500 agent steps on one env (too short for most episodes to finish).
# Scores after a quick run mean nothing; it checks that everything runs end to end.

num_env_steps_progress: 2000
num_env_steps_compress: 1000
num_env_steps_agnostic: 2000
num_env_steps_agnostic_compress: 2000
num_samples_drawn: 4
ewc_start: 400
eval_steps: 500
eval_envs: 1
num_steps_fisher: 10
checkpoint_every: 20000
eval_episodes: 2
log_every: 5
