"""The Meta-Environment: the games (Atari through ale-py, MinAtar through gymnax or the reference
minatar, any vector-observation gymnasium env), their unified actions and vector envs."""
