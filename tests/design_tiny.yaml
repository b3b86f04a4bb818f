# made up (the tiny runs' scores mean nothing): the reports' normalised metrics have their ends
questions: two-task
reference_scores: {MinAtar/Breakout: 1.0, MinAtar/SpaceInvaders: 3.0}
