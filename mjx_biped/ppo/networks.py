"""Policy and value networks with one interface for feed-forward and recurrent models.

Configuration 1 (MLP) is built with brax's own network factory (``brax.training.agents.ppo.networks``), so its
parameters are exactly brax's and brax's PPO loss can be evaluated on them (the loss-parity test).
Configurations 2 and 3 (LSTM then dense) are flax modules of the same shape of interface: an LSTM cell on the
normalised observation, then dense layers, then the distribution parameters / the value; separate networks for
policy and value. The hidden state is carried across steps and reset to zero at episode starts.

Interface (``ActorCritic``):
  init(key) -> params {"policy": ..., "value": ...}
  initial_carry(batch) -> carry (an empty tuple for the MLP)
  step(norm, params, carry, obs[B, D], reset[B]) -> carry, dist_params, value[B]
  sequence(norm, params, carry0, obs[T, B, D], reset[T, B]) -> dist_params[T, B], value[T, B]
The carry is reset (to zeros) *before* the step wherever ``reset`` is true.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Callable, Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp
from mjx_biped import _quiet_warp  # noqa: F401  (before brax / mujoco.mjx: silences Warp's probe)
from brax.training import distribution as brax_distribution
from brax.training.acme import running_statistics
from brax.training.agents.ppo import networks as brax_ppo_networks

from mjx_biped.ppo.configs import NetworkConfig

ACTIVATIONS = {"relu": nn.relu, "tanh": nn.tanh, "elu": nn.elu, "swish": nn.swish}


class ClippedNormalDistribution(brax_distribution.NormalDistribution):
    """brax's Gaussian (parameters = (loc, scale)) whose postprocessing clips the sample to [-1, 1].

    Log-probabilities and entropy are those of the unclipped Gaussian sample, as in Stable-Baselines3 (the
    sample is stored as the raw action and clipped only where it is sent to the environment). The mode is the
    clipped mean.
    """

    def postprocess(self, event):
        return jnp.clip(event, -1.0, 1.0)


def make_distribution(cfg: NetworkConfig, action_size: int):
    if cfg.action_distribution == "clipped_normal":
        return ClippedNormalDistribution(event_size=action_size)
    if cfg.action_distribution == "tanh_normal":
        return brax_distribution.NormalTanhDistribution(event_size=action_size)
    raise ValueError(f"unknown action distribution {cfg.action_distribution!r}")


def _kernel_inits(cfg: NetworkConfig):
    if cfg.kernel_init == "orthogonal":
        return (jax.nn.initializers.orthogonal(math.sqrt(2.0)), jax.nn.initializers.orthogonal(0.01),
                jax.nn.initializers.orthogonal(1.0))
    lu = jax.nn.initializers.lecun_uniform()
    return lu, lu, lu


@dataclasses.dataclass(frozen=True)
class ActorCritic:
    config: NetworkConfig
    observation_size: int
    action_size: int
    distribution: Any
    init: Callable
    initial_carry: Callable
    step: Callable
    sequence: Callable

    @property
    def recurrent(self) -> bool:
        return self.config.recurrent


def _preprocess(normalize_observations: bool):
    return running_statistics.normalize if normalize_observations else (lambda obs, _: obs)


def make_mlp(cfg: NetworkConfig, observation_size: int, action_size: int,
             normalize_observations: bool = True) -> tuple[ActorCritic, Any]:
    """Configuration 1 through brax's factory. Returns (ActorCritic, brax PPONetworks sharing its params)."""
    hidden_init, mean_init, _ = _kernel_inits(cfg)
    brax_nets = brax_ppo_networks.make_ppo_networks(
        observation_size, action_size,
        preprocess_observations_fn=_preprocess(normalize_observations),
        policy_hidden_layer_sizes=tuple(cfg.policy_hidden), value_hidden_layer_sizes=tuple(cfg.value_hidden),
        activation=ACTIVATIONS[cfg.activation],
        distribution_type="normal" if cfg.action_distribution == "clipped_normal" else "tanh_normal",
        noise_std_type="log", init_noise_std=cfg.init_std, state_dependent_std=False,
        policy_network_kernel_init_fn=lambda: hidden_init, value_network_kernel_init_fn=lambda: hidden_init,
        mean_kernel_init_fn=(lambda: mean_init) if cfg.action_distribution == "clipped_normal" else None,
    )
    dist = make_distribution(cfg, action_size)
    if cfg.action_distribution == "clipped_normal":
        # brax's "normal" policy module already returns (loc, scale); use our clipping postprocessor.
        brax_nets = brax_nets.replace(parametric_action_distribution=dist)
    pol, val = brax_nets.policy_network, brax_nets.value_network

    def init(key):
        kp, kv = jax.random.split(key)
        return {"policy": pol.init(kp), "value": val.init(kv)}

    def initial_carry(batch: int):
        return ()

    def step(norm, params, carry, obs, reset):
        del reset
        return carry, pol.apply(norm, params["policy"], obs), val.apply(norm, params["value"], obs)

    def sequence(norm, params, carry0, obs, reset):
        del carry0, reset
        return pol.apply(norm, params["policy"], obs), val.apply(norm, params["value"], obs)

    return ActorCritic(cfg, observation_size, action_size, dist, init, initial_carry, step, sequence), brax_nets


class _RecurrentHead(nn.Module):
    """LSTM cell -> dense layers -> output. One time step; ``carry`` is (c, h) of shape [B, lstm_size].
    ``head`` (the dense layers, any leading axes) applies alone, so a sequence runs it once on all its steps
    (the sequence computes the cell from its parameters, ``_gate_weights``)."""
    lstm_size: int
    hidden: Sequence[int]
    out_size: int
    activation: Callable
    kernel_init: Callable
    out_init: Callable

    def setup(self):
        self.lstm = nn.OptimizedLSTMCell(self.lstm_size)
        for i, w in enumerate(self.hidden):
            setattr(self, f"hidden_{i}", nn.Dense(w, kernel_init=self.kernel_init))
        self.out = nn.Dense(self.out_size, kernel_init=self.out_init)

    def head(self, h):
        for i in range(len(self.hidden)):
            h = self.activation(getattr(self, f"hidden_{i}")(h))
        return self.out(h)

    def __call__(self, carry, x):
        carry, h = self.lstm(carry, x)
        return carry, self.head(h)


class _LogStd(nn.Module):
    size: int
    init_std: float

    @nn.compact
    def __call__(self):
        return self.param("log_std", lambda _: jnp.full((self.size,), jnp.log(self.init_std)))


def _gate_weights(head_params):
    """(W_x [D, 4L], W_h [L, 4L], b [4L]) of a ``_RecurrentHead``'s ``nn.OptimizedLSTMCell``, its gates
    concatenated in the cell's order i, f, g, o (the bias is on the hidden-state projection, as in flax)."""
    cell = head_params["params"]["lstm"]
    cat = lambda kind, leaf: jnp.concatenate([cell[f"{kind}{gate}"][leaf] for gate in "ifgo"], axis=-1)
    return cat("i", "kernel"), cat("h", "kernel"), cat("h", "bias")


def make_lstm(cfg: NetworkConfig, observation_size: int, action_size: int,
              normalize_observations: bool = True) -> ActorCritic:
    hidden_init, mean_init, value_out_init = _kernel_inits(cfg)
    dist = make_distribution(cfg, action_size)
    act = ACTIVATIONS[cfg.activation]
    clipped = cfg.action_distribution == "clipped_normal"
    policy_out = action_size if clipped else 2 * action_size
    pol = _RecurrentHead(cfg.lstm_size, tuple(cfg.policy_hidden), policy_out, act, hidden_init, mean_init)
    val = _RecurrentHead(cfg.lstm_size, tuple(cfg.value_hidden), 1, act, hidden_init, value_out_init)
    log_std = _LogStd(action_size, cfg.init_std)
    pre = _preprocess(normalize_observations)
    L = cfg.lstm_size

    def zeros(batch):
        return (jnp.zeros((batch, L)), jnp.zeros((batch, L)))

    def initial_carry(batch: int):
        return {"policy": zeros(batch), "value": zeros(batch)}

    def init(key):
        kp, kv, ks = jax.random.split(key, 3)
        x = jnp.zeros((1, observation_size))
        params = {"policy": {"net": pol.init(kp, zeros(1), x)}, "value": val.init(kv, zeros(1), x)}
        if clipped:
            params["policy"]["log_std"] = log_std.init(ks)
        return params

    def _reset(carry, reset):
        keep = (1.0 - reset.astype(jnp.float32))[:, None]
        return jax.tree.map(lambda c: c * keep, carry)

    def outputs(params, out, v):
        if clipped:
            std = jnp.broadcast_to(jnp.exp(log_std.apply(params["policy"]["log_std"])), out.shape)
            return (out, std), v[..., 0]
        return out, v[..., 0]

    def step(norm, params, carry, obs, reset):
        x = pre(obs, norm)
        cp, out = pol.apply(params["policy"]["net"], _reset(carry["policy"], reset), x)
        cv, v = val.apply(params["value"], _reset(carry["value"], reset), x)
        dist_params, value = outputs(params, out, v)
        return {"policy": cp, "value": cv}, dist_params, value

    def sequence(norm, params, carry0, obs, reset):
        """Same values as ``step`` applied over time, computed the way cuDNN computes an LSTM layer: the input
        projections of all T steps and of both cells (policy and value) as one matrix product before the scan;
        in the scan one batched product of the two cells' hidden states, the gates and the carry reset; the
        dense heads once on all T steps after it. A recurrent minibatch step on a GPU is bound by the number
        of kernels and loop iterations, not by arithmetic (bench/network_step.py, docs/performance.md).
        ``step`` stays flax's cell, so the test of this function against a loop of ``step``
        (tests/test_ppo.py) checks it against flax's own LSTM."""
        x = pre(obs, norm)
        pp, pv = params["policy"]["net"], params["value"]
        w_x, w_h, b = (jnp.stack(w) for w in zip(_gate_weights(pp), _gate_weights(pv)))  # cells on axis 0
        x_gates = jnp.einsum("tbd,kdg->tkbg", x, w_x) + b[None, :, None, :]             # [T, 2, B, 4L]
        stack = lambda i: jnp.stack([carry0["policy"][i], carry0["value"][i]])           # [2, B, L]

        def body(ch, xs):
            xg, rt = xs
            keep = (1.0 - rt.astype(jnp.float32))[None, :, None]
            c, h = ch[0] * keep, ch[1] * keep
            gi, gf, gg, go = jnp.split(xg + jnp.einsum("kbl,klg->kbg", h, w_h), 4, axis=-1)
            c = jax.nn.sigmoid(gf) * c + jax.nn.sigmoid(gi) * jnp.tanh(gg)
            h = jax.nn.sigmoid(go) * jnp.tanh(c)
            return (c, h), h
        _, hs = jax.lax.scan(body, (stack(0), stack(1)), (x_gates, reset),
                             unroll=min(x.shape[0], cfg.sequence_unroll))                 # [T, 2, B, L]
        return outputs(params, pol.apply(pp, hs[:, 0], method=_RecurrentHead.head),
                       val.apply(pv, hs[:, 1], method=_RecurrentHead.head))

    return ActorCritic(cfg, observation_size, action_size, dist, init, initial_carry, step, sequence)


def make_actor_critic(cfg: NetworkConfig, observation_size: int, action_size: int,
                      normalize_observations: bool = True) -> ActorCritic:
    if cfg.kind == "mlp":
        return make_mlp(cfg, observation_size, action_size, normalize_observations)[0]
    if cfg.kind == "lstm":
        return make_lstm(cfg, observation_size, action_size, normalize_observations)
    raise ValueError(f"unknown network kind {cfg.kind!r}")


def make_inference_fn(nets: ActorCritic, deterministic: bool = True):
    """policy(norm, params, carry, obs, reset, key) -> carry, action in [-1, 1] (for evaluation code)."""

    def policy(norm, params, carry, obs, reset, key=None):
        carry, dist_params, _ = nets.step(norm, params, carry, obs, reset)
        if deterministic:
            return carry, nets.distribution.mode(dist_params)
        return carry, nets.distribution.sample(dist_params, key)

    return policy
