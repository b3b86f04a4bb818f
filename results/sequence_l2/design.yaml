# What a report of configs/minatar_sequence.yaml's runs, one visit each, asks (analysis.design):
# `bin/sweep --config configs/minatar_sequence.yaml --design configs/designs/minatar_sequence.yaml`.
# Questions: the sequence's (analysis/questions.py SEQUENCE_QUESTIONS), pre-registered in
# docs/notebook.md.
questions: sequence
# From-scratch A2C at each game's budget (Breakout and SpaceInvaders 300k, Asterix and Seaquest 1M
# env steps), mean of seeds 300-304 (docs/notebook.md, "Calibration of the new games").
reference_scores: {MinAtar/Breakout: 7.789, MinAtar/SpaceInvaders: 37.472, MinAtar/Asterix: 12.179,
                   MinAtar/Seaquest: 3.282}
