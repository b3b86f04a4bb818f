"""What `bin/bench` times: the phases through the training code (measure), the config it times
(bench_setup), and the two loops beside it: the fused reference (the bound of this learner) and the
PyTorch loop."""
