import os

# Tests run on the CPU, one XLA thread pool shared with the emulator.
os.environ.setdefault("JAX_PLATFORMS", "cpu")
