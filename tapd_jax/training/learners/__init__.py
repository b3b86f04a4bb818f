"""One learner per phase kind: what a phase trains, how it acts, and what it leaves behind.

Every rollout learner has the same interface, over a *carry* (a pytree holding the phase's
running state: the train states it moves, the parameters it reads, the RNG key and its counters):

- `begin(agent, position, phase) -> (agent, position)`: once, when the phase starts (not when a
  run resumes inside it): a fresh active column, laterals on or off, a new Progressive column;
- `begun(agent, phase) -> Record | None`: a row for a run file about what begin did (a new
  Progressive column's parameter count), or None;
- `init(agent, position, phase) -> carry`: the running state, taken from the agent;
- `act(carry, obs) -> (actions, carry, extras)`: one acting step (extras: the KB activations the
  update reuses, or None);
- `value(carry, obs) -> values`: V of a truncated episode's final observation (None: no returns);
- `update(carry, batch) -> (carry, metrics)`: one update on a rollout;
- `write(carry, agent) -> agent`: the running state back into the agent (mid-phase checkpoints);
- `finish(carry, agent, position, phase) -> (agent, position, summary)`: after the last update;
  `summary` (or None) is a row of numbers for the `<label>_estimate` log.

act, value and update are pure functions built from the jitted steps (`core.steps`), so the host
loop and the fused chunks over JAX-native envs (`training.chunks`: many rollouts and updates in
one jitted call) drive them alike. Learners know nothing of the loop, the runner, logs or files;
`checkpoints_mid_phase` False means a stop inside the phase abandons it (the resumed run redoes it
whole); `fuses` False keeps a kind's phases one call an update on JAX-native envs too.
"""

from tapd_jax.training.learners.active import ActiveCarry, ExploreLearner, ProgressLearner
from tapd_jax.training.learners.base import Learner, Record, RunSteps
from tapd_jax.training.learners.baselines import ColumnLearner, OnlineEWCLearner
from tapd_jax.training.learners.evaluator import Evaluator
from tapd_jax.training.learners.kb import CompressLearner, FisherLearner

__all__ = [
    "ActiveCarry",
    "ColumnLearner",
    "CompressLearner",
    "Evaluator",
    "ExploreLearner",
    "FisherLearner",
    "Learner",
    "OnlineEWCLearner",
    "ProgressLearner",
    "Record",
    "RunSteps",
]
