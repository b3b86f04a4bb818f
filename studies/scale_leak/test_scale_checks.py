"""The study's two scale experiments (scale_checks.py) under the defaults and the paper-literal
settings: the defaults keep the policy's entropy, the paper's settings collapse it."""

from studies.scale_leak import scale_checks
from tapd_jax.experiment.config import PAPER_LITERAL, Config


def test_offset_experiment_defaults_keep_the_entropy_paper_literal_collapses():
    """Reward -5 + N(0, 0.5^2), non-episodic, 25 updates: rewards over the running std of the
    discounted return (the default) keep the policy's entropy above 1.0 (ln 6 = 1.79 is uniform;
    this test takes seed 0; seed 1 dips lower and recovers: docs/notebook.md, The two experiments);
    the raw ones drive it to one action. The centred normalisations keep it near 1.79 for every
    seed."""
    kept = scale_checks.offset_experiment(Config())
    assert min(kept["entropy"]) > 1.0, kept["entropy"]
    centred = scale_checks.offset_experiment(
        Config(intrinsic_reward_norm="centred_return_std"), seed=1
    )
    assert min(centred["entropy"]) > 1.5, centred["entropy"]
    collapsed = scale_checks.offset_experiment(Config(**PAPER_LITERAL))
    assert collapsed["entropy"][-1] < 0.1, collapsed["entropy"]
    assert collapsed["value_mean"][-1] < -100  # the value chasing -5 / (1 - gamma)


def test_fresh_column_reading_a_kb_of_value_minus_300():
    """Default (value adaptor at zero): |V| of fresh columns below 5 and the zero-reward progress
    keeps its entropy; orthogonal (+-1): |V| about 300 and the policy collapses within 10
    updates."""
    default = scale_checks.kb_value_experiment(Config())
    assert max(default["start_abs_value_max"]) < 5.0, default
    assert min(default["entropy"]) > 1.5, default["entropy"]
    literal = scale_checks.kb_value_experiment(Config(**PAPER_LITERAL))
    assert min(literal["start_abs_value_max"]) > 250.0, literal
    assert literal["entropy"][-1] < 0.5, literal["entropy"]
