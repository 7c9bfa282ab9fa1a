"""The gait generator network: ``f(speed_mps, leg_r_m, leg_l_m) -> 32 x 6 cycle`` through FFT coefficients.

Network input is the authors' scaling ``[v / 3, leg_r / 1.5, leg_l / 1.5]``. The output has
``N_FEATURES + 1`` units: the 204 Fourier features (see ``fourier``), standardised with the training set's
mean and SD, and the standardised log of the cycle period. The loss is computed on the reconstructed
time-domain cycle (inverse FFT of the de-standardised output, as the paper's ``Q-hat``), each joint scaled by
its SD over the training set, plus the squared error of the standardised log period.

Training (``train_models``) fits several models at once with ``vmap`` — seeds and learning rates of one
architecture and batch size — with Adam, shuffled minibatches, and early stopping on the loss of held-out
*subjects*: each model keeps its best parameters, and training stops when no model improved for
``patience_epochs``.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Callable, Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import optax

from mjx_biped.gait import fourier
from mjx_biped.gait.cycles import GaitCorpus

INPUT_SCALE = np.array([1.0 / 3.0, 1.0 / 1.5, 1.0 / 1.5], dtype=np.float32)
ACTIVATIONS: dict[str, Callable] = {"relu": nn.relu, "tanh": nn.tanh}


@dataclasses.dataclass(frozen=True)
class GeneratorConfig:
    """Architecture and optimisation of one generator (defaults: the paper's best model)."""
    hidden_layers: int = 2
    width: int = 512
    activation: str = "relu"
    learning_rate: float = 1e-4
    batch_size: int = 64
    max_epochs: int = 10_000
    patience_epochs: int = 300
    epochs_per_call: int = 50

    def __post_init__(self):
        if self.activation not in ACTIVATIONS:
            raise ValueError(f"activation {self.activation!r} is not one of {sorted(ACTIVATIONS)}")
        for name in ("hidden_layers", "width", "batch_size", "max_epochs", "patience_epochs", "epochs_per_call"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"GeneratorConfig.{name} must be >= 1, got {getattr(self, name)}")
        if not self.learning_rate > 0:
            raise ValueError(f"GeneratorConfig.learning_rate must be > 0, got {self.learning_rate}")


class GeneratorMLP(nn.Module):
    hidden_layers: int
    width: int
    activation: str

    @nn.compact
    def __call__(self, x):
        act = ACTIVATIONS[self.activation]
        for _ in range(self.hidden_layers):
            x = act(nn.Dense(self.width)(x))
        return nn.Dense(fourier.N_FEATURES + 1)(x)


@dataclasses.dataclass(frozen=True)
class Standardiser:
    """Output statistics of the training set (numpy; become constants in jitted code)."""
    feature_mean: np.ndarray   # [204]
    feature_sd: np.ndarray     # [204], 1 where a feature does not vary (DC / Nyquist imaginary parts)
    log_period_mean: float
    log_period_sd: float
    joint_sd_rad: np.ndarray   # [6] SD of the angles over the training set, scales the loss

    @classmethod
    def fit(cls, corpus: GaitCorpus) -> "Standardiser":
        feats = np.asarray(fourier.to_features(fourier.encode(corpus.cycles_rad)))
        sd = feats.std(axis=0)
        log_t = np.log(corpus.period_s)
        return cls(feature_mean=feats.mean(axis=0).astype(np.float32),
                   feature_sd=np.where(sd > 1e-8, sd, 1.0).astype(np.float32),
                   log_period_mean=float(log_t.mean()), log_period_sd=float(max(log_t.std(), 1e-3)),
                   joint_sd_rad=corpus.cycles_rad.reshape(-1, 6).std(axis=0).astype(np.float32))

    def to_dict(self) -> dict:
        return {k: np.asarray(v, dtype=np.float32) for k, v in dataclasses.asdict(self).items()}

    @classmethod
    def from_dict(cls, d: dict) -> "Standardiser":
        return cls(feature_mean=np.asarray(d["feature_mean"], np.float32),
                   feature_sd=np.asarray(d["feature_sd"], np.float32),
                   log_period_mean=float(d["log_period_mean"]), log_period_sd=float(d["log_period_sd"]),
                   joint_sd_rad=np.asarray(d["joint_sd_rad"], np.float32))


def network_inputs(speed_mps, leg_r_m, leg_l_m):
    """The network's scaled input ``[..., 3]``."""
    x = jnp.stack(jnp.broadcast_arrays(jnp.asarray(speed_mps, jnp.float32), jnp.asarray(leg_r_m, jnp.float32),
                                       jnp.asarray(leg_l_m, jnp.float32)), axis=-1)
    return x * INPUT_SCALE


def decode_output(out, stats: Standardiser):
    """Network output ``[..., 205]`` -> (real ``[..., 6, 17]``, imag ``[..., 6, 17]``, period_s ``[...]``)."""
    feats = out[..., : fourier.N_FEATURES] * stats.feature_sd + stats.feature_mean
    re, im = fourier.from_features(feats)
    period_s = jnp.exp(out[..., fourier.N_FEATURES] * stats.log_period_sd + stats.log_period_mean)
    return re, im, period_s


def corpus_arrays(corpus: GaitCorpus) -> dict[str, np.ndarray]:
    return {"x": np.asarray(network_inputs(corpus.speed_mps, corpus.leg_length_m[:, 0], corpus.leg_length_m[:, 1])),
            "cycles": corpus.cycles_rad.astype(np.float32),
            "log_period": np.log(corpus.period_s).astype(np.float32)}


def make_loss(model: GeneratorMLP, stats: Standardiser):
    def loss_fn(params, x, cycles, log_period):
        out = model.apply({"params": params}, x)
        re, im, period_s = decode_output(out, stats)
        err_angle = (fourier.decode(re, im) - cycles) / stats.joint_sd_rad
        err_period = (jnp.log(period_s) - log_period) / stats.log_period_sd
        return jnp.mean(err_angle ** 2) + jnp.mean(err_period ** 2)
    return loss_fn


def split_by_subject(corpus: GaitCorpus, held_out_fraction: float, seed: int):
    """Split subjects (not cycles) into two disjoint sets; returns (kept, held_out) corpora."""
    subjects = np.array(corpus.subjects)
    if len(subjects) < 2:
        raise ValueError(f"a subject split needs at least 2 subjects, the corpus has {len(subjects)}")
    n_out = min(max(1, int(round(held_out_fraction * len(subjects)))), len(subjects) - 1)
    held = set(np.random.default_rng(seed).permutation(subjects)[:n_out].tolist())
    mask = np.array([s in held for s in corpus.subject])
    return corpus.select(~mask), corpus.select(mask)


@dataclasses.dataclass
class TrainResult:
    params: list          # one parameter pytree per model (best on the validation subjects)
    best_val_loss: np.ndarray
    best_epoch: np.ndarray
    epochs_run: int
    history: dict         # "train_loss", "val_loss": [epochs_run, n_models]
    stats: Standardiser
    wall_s: float


def train_models(config: GeneratorConfig, train: GaitCorpus, val: GaitCorpus,
                 learning_rates: Sequence[float], seeds: Sequence[int], progress: bool = True) -> TrainResult:
    """Train ``len(seeds)`` models (``learning_rates`` one per model) of one architecture, vmapped."""
    if len(learning_rates) != len(seeds):
        raise ValueError(f"one learning rate per seed: got {len(learning_rates)} rates, {len(seeds)} seeds")
    if config.batch_size > len(train):
        raise ValueError(f"batch_size {config.batch_size} exceeds the {len(train)} training cycles")
    t0 = time.time()
    stats = Standardiser.fit(train)
    model = GeneratorMLP(config.hidden_layers, config.width, config.activation)
    loss_fn = make_loss(model, stats)
    tr = {k: jnp.asarray(v) for k, v in corpus_arrays(train).items()}
    va = {k: jnp.asarray(v) for k, v in corpus_arrays(val).items()}
    n_models = len(seeds)
    keys = jnp.stack([jax.random.PRNGKey(int(s)) for s in seeds])
    params = jax.vmap(lambda k: model.init(k, tr["x"][:1])["params"])(keys)
    opt = optax.inject_hyperparams(optax.adam)(learning_rate=1e-3)
    opt_state = jax.vmap(opt.init)(params)
    opt_state.hyperparams["learning_rate"] = jnp.asarray(learning_rates, jnp.float32)
    n_batches = len(train) // config.batch_size
    grad_fn = jax.value_and_grad(loss_fn)

    def one_model_epoch(params, opt_state, key):
        order = jax.random.permutation(key, len(train))[: n_batches * config.batch_size]
        order = order.reshape(n_batches, config.batch_size)

        def sgd_step(carry, idx):
            p, s = carry
            loss, g = grad_fn(p, tr["x"][idx], tr["cycles"][idx], tr["log_period"][idx])
            updates, s = opt.update(g, s, p)
            return (optax.apply_updates(p, updates), s), loss

        (params, opt_state), losses = jax.lax.scan(sgd_step, (params, opt_state), order)
        val_loss = loss_fn(params, va["x"], va["cycles"], va["log_period"])
        return params, opt_state, jnp.mean(losses), val_loss

    @jax.jit
    def run_chunk(carry, keys):
        def epoch(carry, key_epoch):
            params, opt_state, best_params, best_val, best_epoch, epoch_idx = carry
            ks = jax.random.split(key_epoch, n_models)
            params, opt_state, train_loss, val_loss = jax.vmap(one_model_epoch)(params, opt_state, ks)
            better = val_loss < best_val
            best_params = jax.tree.map(
                lambda b, p: jnp.where(better.reshape((-1,) + (1,) * (p.ndim - 1)), p, b), best_params, params)
            best_val = jnp.where(better, val_loss, best_val)
            best_epoch = jnp.where(better, epoch_idx, best_epoch)
            return (params, opt_state, best_params, best_val, best_epoch, epoch_idx + 1), (train_loss, val_loss)
        return jax.lax.scan(epoch, carry, keys)

    carry = (params, opt_state, params, jnp.full((n_models,), jnp.inf), jnp.zeros((n_models,), jnp.int32),
             jnp.asarray(0, jnp.int32))
    key = jax.random.PRNGKey(int(seeds[0]) + 7919)
    hist_train, hist_val = [], []
    epochs = 0
    while epochs < config.max_epochs:
        n = min(config.epochs_per_call, config.max_epochs - epochs)
        key, sub = jax.random.split(key)
        carry, (tl, vl) = run_chunk(carry, jax.random.split(sub, n))
        hist_train.append(np.asarray(tl)); hist_val.append(np.asarray(vl))
        epochs += n
        best_val, best_epoch = np.asarray(carry[3]), np.asarray(carry[4])
        if progress:
            rate = epochs / (time.time() - t0)
            print(f"  epoch {epochs:5d}  train {hist_train[-1][-1].mean():.4f}  val best {best_val.min():.4f}"
                  f"  ({rate:.0f} epochs/s)", flush=True)
        if np.all(epochs - 1 - best_epoch >= config.patience_epochs):
            break
    best_params = carry[2]
    return TrainResult(
        params=[jax.tree.map(lambda a, i=i: np.asarray(a[i]), best_params) for i in range(n_models)],
        best_val_loss=np.asarray(carry[3]), best_epoch=np.asarray(carry[4]), epochs_run=epochs,
        history={"train_loss": np.concatenate(hist_train), "val_loss": np.concatenate(hist_val)},
        stats=stats, wall_s=time.time() - t0)
