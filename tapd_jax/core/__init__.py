"""The pure numerics: networks, convolution, losses, Fisher, reward normalisation, the train
states and the jitted steps. Functions of arrays and pytrees; no files, no envs, no loops."""
