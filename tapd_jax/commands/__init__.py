"""The command lines: bin/train, bin/evaluate, bin/sweep, bin/report, bin/bench (and --video)."""
