import jax.numpy as jnp
import numpy as np

from tapd_jax.core.state import make_optimizer
from tapd_jax.experiment.config import Config
from tapd_jax.training.settings import hyperparams


def _torch_rmsprop(params, grads_seq, lr, alpha, eps, max_norm):
    """torch.optim.RMSprop (centered=False, momentum=0) after clip_grad_norm_, written out."""
    p = np.array(params, np.float64)
    sq = np.zeros_like(p)
    for g in grads_seq:
        g = np.array(g, np.float64)
        norm = np.sqrt(np.sum(g**2))
        if norm > max_norm:
            g = g * (max_norm / norm)
        sq = alpha * sq + (1 - alpha) * g * g
        p = p - lr * g / (np.sqrt(sq) + eps)
    return p


def _run(cfg, params, grads_seq):
    tx = make_optimizer(hyperparams(cfg).optimiser)
    p = {"w": jnp.asarray(params, jnp.float32)}
    state = tx.init(p)
    for g in grads_seq:
        upd, state = tx.update({"w": jnp.asarray(g, jnp.float32)}, state, p)
        p = {"w": p["w"] + upd["w"]}
    return np.asarray(p["w"])


def test_one_step_matches_pytorch_arithmetic():
    cfg = Config()
    params, g = (
        [0.5, -1.0, 2.0],
        [[1e-4, -2e-4, 3e-6]],
    )  # small gradients: where eps placement matters
    got = _run(cfg, params, g)
    # by hand: sq = 0.01 g^2, step = lr g / (0.1 |g| + 1e-5)
    gg = np.array(g[0])
    hand = np.array(params) - 7e-4 * gg / (np.sqrt(0.01 * gg**2) + 1e-5)
    np.testing.assert_allclose(got, hand, rtol=1e-5)
    np.testing.assert_allclose(got, _torch_rmsprop(params, g, 7e-4, 0.99, 1e-5, 0.5), rtol=1e-5)


def test_clipping_and_several_steps_match_pytorch():
    cfg = Config()
    rng = np.random.default_rng(0)
    params = rng.normal(size=5)
    grads = [rng.normal(size=5) * s for s in (10.0, 0.01, 1.0, 3.0)]  # clipped and unclipped steps
    np.testing.assert_allclose(
        _run(cfg, params, grads), _torch_rmsprop(params, grads, 7e-4, 0.99, 1e-5, 0.5), rtol=1e-4
    )
