# TAPD at MinAtar scale (issue 13): every phase of the method and every baseline learns on a CPU in minutes.
# `bin/train --variation 1 --config configs/minatar.yaml`; the other methods run on the same file
# (`--method progress-compress` ..., or `bin/sweep --config configs/minatar.yaml`).
#
# Tasks: MinAtar Breakout then SpaceInvaders, visited 3 times each as in the paper. They are the two
# MinAtar games on which plain A2C's first visit is clearly above the random policy at a small
# budget (criterion: the mean score of the episodes ending in the last 50k env steps of the visit is
# at least 3x the random mean and above random mean + 3 random std, tapd_jax/random_scores.json; the
# README's "MinAtar scale" gives the numbers over 3 seeds). Asterix and Seaquest pass only after
# 400k-800k env steps, Freeway not within 1M.
# Task-agnostic games: SpaceInvaders (a downstream task, as the paper's SpaceInvaders and BeamRider
# were) and Freeway (never a task: A2C cannot learn it from its sparse reward at this budget, so it
# is met only through the intrinsic reward). Breakout is a downstream task the exploration never saw.
# All three step as gymnax ports under lax.scan (minatar_source auto).
#
# Step counts: progress 200k (SpaceInvaders decides it: 3 of 3 seeds pass at 200k, 2 of 3 at 150k;
# Breakout passes at 100k); compress 40k (EWC on after 20k, half of it as in the paper) and the
# task-agnostic explore 40k / compress 20k; 4 draws instead of 25. The rest is the paper's table at
# MinAtar's usual shape: 64 envs x 5 steps, sticky actions 0.1.

tasks: [MinAtar/Breakout, MinAtar/SpaceInvaders]
# Reference scores: from-scratch A2C at this budget (one visit of 200k env steps; greedy,
# eval_steps agent steps), mean of seeds 100-102 (3.01, 5.07, 4.81 and 32.33, 27.15, 34.48;
# results/references_minatar). The reports' normalised score is (score - random) / (reference -
# random); a budget changed on the command line needs references of its own.
reference_scores: {MinAtar/Breakout: 4.295, MinAtar/SpaceInvaders: 31.32}
agnostic_tasks: [MinAtar/SpaceInvaders, MinAtar/Freeway]
sticky_action_prob: 0.1
num_processes: 64
num_steps: 5
num_visits: 3
num_env_steps_progress: 200000
num_env_steps_compress: 40000
ewc_start: 20000
num_env_steps_agnostic: 40000
num_env_steps_agnostic_compress: 20000
num_samples_drawn: 4
num_steps_fisher: 100
batch_size_fisher: 32
eval_envs: 16
eval_steps: 24000
eval_episodes: 20
checkpoint_every: 100000
log_every: 10
