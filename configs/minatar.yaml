# TAPD at MinAtar scale, calibrated (docs/notebook.md, "The calibrated comparison"): every phase of
# the method and every baseline learns on a CPU in minutes, with tasks learned well enough that
# forgetting shows. `bin/train --variation 1 --config configs/minatar.yaml`; the other methods run
# on the same file (`--method progress-compress` ..., or `bin/sweep --config configs/minatar.yaml`).
#
# Tasks: MinAtar Breakout then SpaceInvaders, visited twice each (the paper visits 3 times; two
# visits keep the comparison of 10 paired seeds inside 3 hours on 2 cores). Task-agnostic games:
# SpaceInvaders (a downstream task, as the paper's SpaceInvaders and BeamRider were) and Freeway
# (never a task: A2C does not learn it from its sparse reward at this budget). All three step as
# gymnax ports under lax.scan (minatar_source auto).
#
# Why these settings differ from configs/paper.yaml's Atari table: they were chosen by a
# calibration sweep of from-scratch A2C (results/calibration: lr 1e-3/2e-3/4e-3 x 300k/500k env
# steps at 16 envs x 20 steps, then entropy 0.03 and 32 envs x 10 steps; seeds 100-102). The rule
# (bin/calibrate learner): the smallest budget at which one setting reaches, on every game, the
# MinAtar paper's AC(lambda) score at the same frames; there the setting with the largest worst-game
# margin. At the paper's lr 7e-4 and 64 envs x 5 steps A2C plateaus near 5 on Breakout by 400k.
#
# The compress (T_kb): 300k env steps (results/compress, results/lambda: the first compress keeps
# 0.99 of Breakout at 100k already; the second, under EWC, needs the longer one). EWC's lambda and
# onset were chosen on held-out seeds 200-205 (results/tuning; docs/notebook.md, "Settings on
# held-out seeds"): lambda 200 with the penalty on from the compress's start (ewc_start 0), the
# largest mean KB score over both tasks of a grid whose points the seeds could not tell apart. The
# same rule picks lambda 60 for Online EWC (its onset: half of each progress phase,
# `--set online-ewc:ewc_lambda=60 --set online-ewc:ewc_start=150000`). The main comparison
# (results/main) ran this file with ewc_start 150000 and Online EWC at lambda 20; its sweep.json
# keeps every run's full config.

tasks: [MinAtar/Breakout, MinAtar/SpaceInvaders]
agnostic_tasks: [MinAtar/SpaceInvaders, MinAtar/Freeway]
sticky_action_prob: 0.1
num_processes: 16
num_steps: 20
lr: 0.002
entropy_coef: 0.01
num_visits: 2
num_env_steps_progress: 300000
num_env_steps_compress: 300000
ewc_start: 0
ewc_lambda: 200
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
