# A short run of the calibrated MinAtar config (configs/minatar.yaml), for a first look at every
# phase of TAPD with real scores: the same learner (16 envs x 20 steps, lr 2e-3, entropy 0.01) and
# the same 300k env steps a task, so the active column learns its tasks as far as the calibration
# did; one visit a task instead of two, 2 task-agnostic draws instead of 4, and a 100k compress
# (EWC from 50k) instead of 300k: the first compress keeps 0.99 of the active column's Breakout at
# 100k already (results/compress); under EWC the second keeps less (P&C's KB over both tasks,
# lambda 200: 0.66 of the references at a 100k compress, 0.92 at 300k; results/lambda).
# The comparison of methods runs configs/minatar.yaml, not this file.
#
# `bin/train --variation 1 --config configs/minatar_short.yaml`

tasks: [MinAtar/Breakout, MinAtar/SpaceInvaders]
agnostic_tasks: [MinAtar/SpaceInvaders, MinAtar/Freeway]
sticky_action_prob: 0.1
num_processes: 16
num_steps: 20
lr: 0.002
entropy_coef: 0.01
num_visits: 1
num_env_steps_progress: 300000
num_env_steps_compress: 100000
ewc_start: 50000
ewc_lambda: 200
num_env_steps_agnostic: 40000
num_env_steps_agnostic_compress: 20000
num_samples_drawn: 2
num_steps_fisher: 100
batch_size_fisher: 32
eval_envs: 16
eval_steps: 24000
eval_episodes: 20
checkpoint_every: 100000
log_every: 10
