# What a report of configs/minatar_short.yaml's runs asks (analysis.design): the same learner and
# task budget as configs/minatar.yaml, so its design (configs/designs/minatar.yaml), the same
# questions and references; `bin/report RUN... --design configs/designs/minatar_short.yaml`.
# Questions: the two-task comparison's (analysis/questions.py QUESTIONS), pre-registered in
# docs/notebook.md.
questions: two-task
# From-scratch A2C at the task's budget (one visit of 300k env steps; greedy, eval_steps agent
# steps), mean of seeds 100-102 of the calibration's chosen setting (results/calibration). The
# normalised score is (score - random) / (reference - random); a budget changed on the command
# line needs references of its own.
reference_scores: {MinAtar/Breakout: 8.204, MinAtar/SpaceInvaders: 34.15}
