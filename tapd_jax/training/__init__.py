"""The training machinery: phase kinds and their learners, the phase loop, rollouts, the runner,
checkpoints, logs and evaluation."""
