# The paper's Table "Hyperparameter values" (TAPD column where the methods differ), field for field.
# Every other key keeps its default (tapd_jax/config.py documents each).

agnostic_phase: false  # True in the TAPD column: set by `--variation N` / a TAPD method, not here.
batch_size_fisher: 32  # Samples per batch of the Fisher estimate.
eval_steps: 100000  # Agent steps per task of an evaluation.
ewc_lambda: 2.0  # Importance lambda of the online-EWC penalty.
ewc_gamma: 0.3  # Forgetting factor of the online Fisher: F <- gamma F_old + F_new.
gamma: 0.99  # Discount factor for rewards.
ewc_start: 150000  # Env steps of a compress phase before the EWC penalty is on.
entropy_coef: 0.01  # Entropy term coefficient of the A2C loss.
lr: 0.0007  # RMSprop learning rate.
eps: 1.0e-5  # RMSprop epsilon (outside the square root, as PyTorch).
alpha: 0.99  # RMSprop smoothing constant (PyTorch's alpha, optax's decay).
num_env_steps_agnostic: 300000  # Env steps of each task-agnostic explore phase.
num_env_steps_compress: 300000  # Env steps of each compress phase (T_kb).
num_env_steps_agnostic_compress: 300000  # Env steps of each compress phase of the task-agnostic phase.
num_env_steps_progress: 2500000  # Env steps of each progress phase (T_active).
num_processes: 10  # Parallel environments.
num_visits: 3  # Visits to every task.
value_loss_coef: 0.5  # Value loss coefficient of the A2C loss.
max_grad_norm: 0.5  # Global-norm gradient clip.
num_steps_fisher: 100  # Batches of the Fisher estimate (T_Fisher).
num_steps: 20  # Rollout length per environment (n of the n-step return).
num_samples_drawn: 25  # Games drawn in the task-agnostic phase.
agnostic_tasks: [SpaceInvaders, BeamRider]  # Games of the task-agnostic phase.
tasks: [Pong, SpaceInvaders, BeamRider, DemonAttack, AirRaid]  # Tasks of the progress and compress phases, in order.
