# The paper's experiment at MinAtar scale (docs/results.md, "Four games in sequence"): four MinAtar
# games, one visit each, every method on configs/minatar.yaml's learner and issue 30's settings.
# `bin/sweep --config configs/minatar_sequence.yaml --orders latin ...` gives each seed its own
# order of the tasks (a row of a balanced Latin square), every method the same one at that seed.
#
# Breakout and SpaceInvaders step as gymnax ports under lax.scan; Asterix and Seaquest on the host
# (the reference minatar: gymnax's Asterix can overwrite an entity, docs/fidelity.md).
# Budgets: Breakout and SpaceInvaders keep configs/minatar.yaml's calibrated 300k; Asterix and
# Seaquest carry their own, chosen on held-out seeds 300-304 (docs/notebook.md, "Calibration of the
# new games"). Its report's questions and reference scores: configs/designs/minatar_sequence.yaml
# (`bin/sweep ... --design configs/designs/minatar_sequence.yaml`). Online EWC runs at issue 30's choice, lambda 60 from 150k env steps of each
# progress phase (`--set online-ewc:ewc_lambda=60 --set online-ewc:ewc_start=150000`).
# Task-agnostic games: SpaceInvaders (the earlier comparison's explored game) and Seaquest (the
# sequence's sparsest reward, the kind of game the paper proposes the phase for).

tasks: [MinAtar/Breakout, MinAtar/SpaceInvaders, MinAtar/Asterix, MinAtar/Seaquest]
task_env_steps_progress: {MinAtar/Asterix: 1000000, MinAtar/Seaquest: 1000000}
agnostic_tasks: [MinAtar/SpaceInvaders, MinAtar/Seaquest]
sticky_action_prob: 0.1
num_processes: 16
num_steps: 20
lr: 0.002
entropy_coef: 0.01
num_visits: 1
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
