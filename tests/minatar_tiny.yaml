# The end-to-end tests' config: every phase kind on MinAtar in seconds (scores mean nothing).
# Every game on the host (reference minatar): at these few steps compilation is most of a run, and
# the lax.scan rollouts compile slower (one test runs them end to end with --minatar-source auto).
minatar_source: host
tasks: [MinAtar/Breakout, MinAtar/SpaceInvaders]
agnostic_tasks: [MinAtar/Breakout, MinAtar/Asterix]
sticky_action_prob: 0.1
num_processes: 8
num_steps: 5
num_visits: 2
num_env_steps_progress: 400
num_env_steps_compress: 200
num_env_steps_agnostic: 200
num_env_steps_agnostic_compress: 200
num_samples_drawn: 2
num_steps_fisher: 2
ewc_start: 80
eval_steps: 80
eval_envs: 2
eval_episodes: 2
checkpoint_every: 200
log_every: 1
