# What a report of configs/minatar.yaml's runs asks (analysis.design):
# `bin/sweep --config configs/minatar.yaml --design configs/designs/minatar.yaml`, or
# `bin/report RUN... --design configs/designs/minatar.yaml`.
# Questions: the two-task comparison's (analysis/questions.py QUESTIONS), pre-registered in
# docs/notebook.md.
questions: two-task
# From-scratch A2C at the task's budget (one visit of 300k env steps; greedy, eval_steps agent
# steps), mean of seeds 100-102 of the calibration's chosen setting (results/calibration). The
# normalised score is (score - random) / (reference - random); a budget changed on the command
# line needs references of its own.
reference_scores: {MinAtar/Breakout: 8.204, MinAtar/SpaceInvaders: 34.15}
