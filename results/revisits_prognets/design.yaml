# What a report of configs/minatar_sequence.yaml's runs with every task visited three times asks
# (analysis.design): `bin/sweep --config configs/minatar_sequence.yaml --set num_visits=3
# --design configs/designs/minatar_revisits.yaml`.
# Questions: the revisits' (analysis/questions.py REVISIT_QUESTIONS), pre-registered in
# docs/notebook.md ("Every task visited three times").
questions: revisits
# The sequence's references (configs/designs/minatar_sequence.yaml): from-scratch A2C at each
# game's budget of one visit, mean of seeds 300-304.
reference_scores: {MinAtar/Breakout: 7.789, MinAtar/SpaceInvaders: 37.472, MinAtar/Asterix: 12.179,
                   MinAtar/Seaquest: 3.282}
