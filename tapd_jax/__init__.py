"""tapd_jax: Task-Agnostic Policy Distillation (continual deep RL) in JAX/Flax."""

__version__ = "0.1.0"
