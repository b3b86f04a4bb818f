import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tapd_jax.core.losses import a2c_loss, entropy, forward_loss, nstep_returns


def _loop_returns(r, term, trunc, v_trunc, boot, gamma):
    T, N = r.shape
    out = np.zeros((T, N))
    for n in range(N):
        nxt = boot[n]
        for t in reversed(range(T)):
            if term[t, n]:
                nxt = r[t, n]
            elif trunc[t, n]:
                nxt = r[t, n] + gamma * v_trunc[t, n]
            else:
                nxt = r[t, n] + gamma * nxt
            out[t, n] = nxt
    return out


class NStepTest(chex.TestCase):
    @chex.variants(with_jit=True, without_jit=True)
    def test_against_plain_loop(self):
        rng = np.random.default_rng(0)
        T, N, gamma = 20, 6, 0.99
        r = rng.normal(size=(T, N)).astype(np.float32)
        term = rng.random((T, N)) < 0.1
        trunc = (rng.random((T, N)) < 0.1) & ~term
        v_trunc = np.where(trunc, rng.normal(size=(T, N)), 0).astype(np.float32)
        boot = rng.normal(size=N).astype(np.float32)
        assert term.any() and trunc.any()
        fn = self.variant(lambda *a: nstep_returns(*a, gamma=gamma))
        got = fn(r, term, trunc, v_trunc, boot)
        np.testing.assert_allclose(
            got, _loop_returns(r, term, trunc, v_trunc, boot, gamma), rtol=1e-5, atol=1e-5
        )

    @chex.variants(with_jit=True, without_jit=True)
    def test_hand_numbers(self):
        # one env, 3 steps, gamma 0.5: a terminal at t=0, a truncation at t=1 (V(final)=4),
        # bootstrap 8.
        r = np.array([[1.0], [2.0], [3.0]], np.float32)
        term = np.array([[True], [False], [False]])
        trunc = np.array([[False], [True], [False]])
        v_trunc = np.array([[0.0], [4.0], [0.0]], np.float32)
        got = self.variant(lambda *a: nstep_returns(*a, gamma=0.5))(
            r, term, trunc, v_trunc, np.array([8.0], np.float32)
        )
        np.testing.assert_allclose(np.asarray(got)[:, 0], [1.0, 2.0 + 0.5 * 4.0, 3.0 + 0.5 * 8.0])


class A2CLossTest(chex.TestCase):
    @chex.variants(with_jit=True, without_jit=True)
    def test_hand_numbers(self):
        logits = jnp.array([[0.0, 0.0], [jnp.log(3.0), 0.0]])  # probs [.5,.5], [.75,.25]
        values = jnp.array([1.0, 2.0])
        actions = jnp.array([0, 1])
        returns = jnp.array([3.0, 1.0])  # advantages 2, -1
        loss, m = self.variant(lambda *a: a2c_loss(*a, value_coef=0.5, entropy_coef=0.01))(
            logits, values, actions, returns
        )
        pg = -(2.0 * np.log(0.5) + (-1.0) * np.log(0.25)) / 2
        vl = (4.0 + 1.0) / 2
        h = (np.log(2.0) + -(0.75 * np.log(0.75) + 0.25 * np.log(0.25))) / 2
        np.testing.assert_allclose(m["policy_loss"], pg, rtol=1e-6)
        np.testing.assert_allclose(m["value_loss"], vl, rtol=1e-6)
        np.testing.assert_allclose(m["entropy"], h, rtol=1e-6)
        np.testing.assert_allclose(loss, pg + 0.5 * vl - 0.01 * h, rtol=1e-6)

    def test_advantage_is_a_constant_in_the_policy_term(self):
        # d loss / d values comes from the value term only: value_coef * mean(2 (V - R)) per sample.
        logits = jnp.array([[0.3, -0.2]])
        g = jax.grad(
            lambda v: a2c_loss(
                logits, v, jnp.array([1]), jnp.array([2.0]), value_coef=0.5, entropy_coef=0.0
            )[0]
        )(jnp.array([0.5]))
        np.testing.assert_allclose(g, [0.5 * 2 * (0.5 - 2.0)], rtol=1e-6)


def test_entropy_uniform():
    np.testing.assert_allclose(entropy(jnp.zeros((2, 4))), [np.log(4)] * 2, rtol=1e-6)


def test_forward_loss_per_sample():
    a = jnp.array([[1.0, 2.0], [0.0, 0.0]])
    b = jnp.array([[0.0, 0.0], [3.0, 4.0]])
    np.testing.assert_allclose(forward_loss(a, b), [5.0, 25.0])
    with pytest.raises(AssertionError):
        forward_loss(a, b[:, :1])
