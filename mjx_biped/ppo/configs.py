"""Training configuration: dataclasses, the named presets, and validation before any compilation.

The paper's PPO hyper-parameters (Table 2; FACTS "PPO (authors' code)", Stable-Baselines3 PPO):
learning rate linear 3e-4 -> 1e-4, entropy coefficient linear 1e-3 -> 1e-4, clip 0.15, 5 epochs,
minibatch 256, rollout horizon 8192 steps, 15 M steps, GAE, target KL 0.2. The values the paper and FACTS do
not give are Stable-Baselines3's defaults, which the authors' code ran with: discount 0.99, GAE lambda 0.95,
gradient-norm clip 0.5, Adam eps 1e-5, value coefficient 0.5 on the mean squared error (here written in
brax's convention, ``0.5 * vf_coef * mse`` with ``vf_coef = 1.0``, the same number), advantages normalised
per minibatch, a state-independent log standard deviation initialised at 0 (std 1), and orthogonal weight
initialisation (gain sqrt(2) hidden, 0.01 on the policy mean).

Rollout horizon mapping. The paper's horizon of 8192 steps is collected by one environment. Here
``num_envs`` environments run in parallel for ``unroll_length`` steps each, so one update sees
``samples_per_update = num_envs * unroll_length`` transitions (8192 x 20 = 163 840 in the ``gpu`` preset,
20 times the paper's window) and the number of updates is ``ceil(total_env_steps / samples_per_update)``
(92 for 15 M).
``minibatch_size`` counts transitions, as the paper's 256 does; an update makes
``num_epochs * samples_per_update / minibatch_size`` gradient steps. Over a whole run the number of gradient
steps is ``num_epochs * total_env_steps / minibatch_size`` whatever the horizon, so ``minibatch_size = 256``
gives the paper's total (5 x 15 M / 256 = 293 k gradient steps) and the paper's sample reuse (presets
``gpu-paper`` and ``gpu-human``, the default on a GPU); the ``gpu`` preset keeps instead the paper's 32
minibatches per epoch, each of 5120 transitions (14.7 k gradient steps in all, 20x larger), for throughput.
For the recurrent configurations a minibatch is made of whole ``unroll_length`` segments of single
environments (truncated back-propagation through time over the unroll), so ``minibatch_size`` must be a
multiple of ``unroll_length``; the MLP shuffles single transitions, as Stable-Baselines3 does.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from typing import Any

from mjx_biped import registry


class ConfigError(ValueError):
    """A bad flag, unknown name or impossible combination, raised before anything is compiled."""


@dataclass(frozen=True)
class Schedule:
    """A value that moves from ``start`` to ``end`` with training progress p in [0, 1].

    kind "constant": start. "linear": start + (end - start) p (the paper's "decays linearly").
    "linear_floor": max(start (1 - p), end) (the authors' Stable-Baselines3 lambda: 3e-4 (1 - p) floored at
    1e-4).
    """
    start: float
    end: float | None = None
    kind: str = "linear"

    KINDS = ("constant", "linear", "linear_floor")


@dataclass(frozen=True)
class NetworkConfig:
    """Policy and value networks (separate, not shared, as in the authors' code).

    kind "mlp": ``policy_hidden`` / ``value_hidden`` dense layers. kind "lstm": an LSTM of ``lstm_size`` units
    on the (normalised) observation, then the dense layers ``policy_hidden`` / ``value_hidden``, for the
    policy and the value separately (sb3-contrib RecurrentPPO's default of separate actor and critic LSTMs).
    action_distribution "clipped_normal": a Gaussian with a state-independent learned log std whose samples
    are clipped to [-1, 1] before they reach the environment; log-probabilities are those of the unclipped
    sample (Stable-Baselines3's DiagGaussian, what the authors trained with). "tanh_normal": brax's
    tanh-squashed Gaussian with a state-dependent softplus std.
    ``sequence_unroll`` (lstm only, speed, not values): time steps of a training segment written out per
    iteration of the scan in ``sequence`` (``lax.scan``'s ``unroll``); on a GPU each loop iteration has a fixed
    cost, on a CPU unrolling only lengthens compilation (bench/network_step.py times both).
    """
    kind: str = "mlp"
    policy_hidden: tuple[int, ...] = (256, 256)
    value_hidden: tuple[int, ...] = (256, 256)
    lstm_size: int = 0
    activation: str = "relu"
    action_distribution: str = "clipped_normal"
    init_std: float = 1.0
    kernel_init: str = "orthogonal"  # "orthogonal" (SB3: gain sqrt 2, policy mean 0.01) or "lecun_uniform" (brax)
    sequence_unroll: int = 1

    KINDS = ("mlp", "lstm")
    DISTRIBUTIONS = ("clipped_normal", "tanh_normal")
    ACTIVATIONS = ("relu", "tanh", "elu", "swish")
    INITS = ("orthogonal", "lecun_uniform")

    @property
    def recurrent(self) -> bool:
        return self.kind == "lstm"


@dataclass(frozen=True)
class PPOConfig:
    total_env_steps: int = 15_000_000
    num_envs: int = 8192
    unroll_length: int = 20
    minibatch_size: int = 5120
    num_epochs: int = 5
    learning_rate: Schedule = Schedule(3e-4, 1e-4, "linear")
    entropy_coef: Schedule = Schedule(1e-3, 1e-4, "linear")
    clip_epsilon: float = 0.15
    discount: float = 0.99
    gae_lambda: float = 0.95
    vf_coef: float = 1.0              # brax convention: value loss = 0.5 * vf_coef * mse (== SB3 vf_coef 0.5)
    max_grad_norm: float | None = 0.5
    adam_eps: float = 1e-5
    target_kl: float | None = 0.2     # SB3: stop the epochs of an update once approx KL > 1.5 * target_kl
    normalize_advantage: bool = True
    normalize_observations: bool = True
    reward_scaling: float = 1.0
    advantage: str = "gae"            # "gae": A = vs - V (the paper's GAE); "brax": r + g vs' - V (brax's loss)
    episode_length: int | None = None  # control steps before truncation; None: the environment's own

    ADVANTAGES = ("gae", "brax")

    @property
    def samples_per_update(self) -> int:
        return self.num_envs * self.unroll_length

    @property
    def num_updates(self) -> int:
        return max(1, math.ceil(self.total_env_steps / self.samples_per_update))


@dataclass(frozen=True)
class TrainConfig:
    name: str = "config1"
    env: str = "biped"               # a name of mjx_biped.registry: "biped" (BipedWalk), "toy", ...
    env_overrides: dict[str, Any] = field(default_factory=dict)   # {config path: value} (see __post_init__)
    network: NetworkConfig = NetworkConfig()
    ppo: PPOConfig = PPOConfig()
    seed: int = 0
    checkpoint_every_updates: int = 10
    keep_checkpoints: int = 3
    log_every_updates: int = 1
    checkpoint_env_state: bool = True  # needed for exact resume (the envs continue mid-episode)

    def __post_init__(self):
        # env_overrides are kept with every key a path of the environment's config ("reward.speed_weight"), as
        # mjx_biped.config_tree spells them: configs saved with the flat layout's names, or given group dicts,
        # compare and save the same. Unknown environments and keys are left for ``validate`` to name.
        if isinstance(self.env_overrides, dict):
            try:
                over = registry.canonical_overrides(self.env, self.env_overrides)
            except ValueError:
                over = dict(self.env_overrides)
            object.__setattr__(self, "env_overrides", over)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @staticmethod
    def from_dict(d: dict) -> "TrainConfig":
        def sched(x):
            return x if isinstance(x, Schedule) else Schedule(**x)
        ppo = dict(d.get("ppo", {}))
        for k in ("learning_rate", "entropy_coef"):
            if k in ppo:
                ppo[k] = sched(ppo[k])
        net = dict(d.get("network", {}))
        for k in ("policy_hidden", "value_hidden"):
            if k in net:
                net[k] = tuple(net[k])
        top = {k: v for k, v in d.items() if k not in ("ppo", "network")}
        return TrainConfig(network=NetworkConfig(**net), ppo=PPOConfig(**ppo), **top)


# ---------------------------------------------------------------------------------------------- presets
MLP_256 = NetworkConfig(kind="mlp", policy_hidden=(256, 256), value_hidden=(256, 256))
LSTM_64_256 = NetworkConfig(kind="lstm", lstm_size=64, policy_hidden=(256,), value_hidden=(256,))
LSTM_256_256 = NetworkConfig(kind="lstm", lstm_size=256, policy_hidden=(256,), value_hidden=(256,))

# name -> (network, environment-config overrides, description). Ablations are of Configuration 1 (paper §5).
CONFIGS: dict[str, tuple[NetworkConfig, dict, str]] = {
    "config1": (MLP_256, {}, "Configuration 1: MLP 256x256 ReLU policy and value"),
    # With the GPU default it needs twice the default step count to walk (docs/training/README.md).
    "config2": (LSTM_64_256, {}, "Configuration 2: LSTM 64 then dense 256 (policy and value); "
                                 "walks at 30 M steps (--total-steps 30000000), not at 15 M"),
    "config3": (LSTM_256_256, {}, "Configuration 3: LSTM 256 then dense 256 (policy and value)"),
    "decay025": (MLP_256, {"reward.imitation_decay_alpha": 0.25}, "Configuration 1, imitation decay alpha 0.25"),
    "decay05": (MLP_256, {"reward.imitation_decay_alpha": 0.5}, "Configuration 1, imitation decay alpha 0.5"),
    "norsi": (MLP_256, {"reset.rsi": False}, "Configuration 1 without reference state initialisation"),
    "ppo_baseline": (MLP_256, {"reward.imitation_reward": False},
                     "PPO baseline: no imitation reward, references still observed"),
    "noref": (MLP_256, {"reward.imitation_reward": False, "reference_in_observation": False},
              "no reference: neither in the observation nor in the reward"),
    # Not in the paper (which trains on flat ground and ramps only): half the episodes on rough training
    # ground, never the evaluation's NP0 / NP1 (EnvConfig.terrain.rough_fraction; docs/training/README.md).
    "config1_rough": (MLP_256, {"terrain.kind": "noisy", "terrain.rough_fraction": 0.5},
                      "Configuration 1 trained partly on rough ground (terrain.rough_fraction, default 0.5; "
                      "not in the paper)"),
    # Not in the paper: no external torque on the torso, so the trunk is balanced through the hips alone, as on
    # a real robot. The speed and torso terms are the ones that walked on the GPU recipe (3 of 3 seeds, 2 of 3
    # with imitation); the gpu-human values tuned for the "world" torque (speed 1.0, torso 0.25) walked in 1 of
    # 3 and imitated in none (docs/training/README.md). A configuration's own values win over a preset's.
    "config1_torso_none": (MLP_256, {"torso_actuation": "none", "reward.speed_weight": 0.6,
                                     "reward.torso_pitch_weight": 0.5},
                           "Configuration 1 with no external torso torque (balance through the hips; "
                           "not in the paper)"),
}

# name -> PPOConfig field overrides (sizes only; hyper-parameters stay the paper's).
# Measured (docs/training/README.md): at equal samples, the paper's minibatch of 256 learns far better than
# larger minibatches (fewer gradient steps): on the CPU, 256 envs x 20, minibatch 1280 had episode reward 466
# at 3 M steps and walked at 0.1-0.25 m/s when asked for 0.4-0.8 m/s; minibatch 256 had 801 at 3 M steps and
# its 6 M-step policy passes the walk test (mean |v - v*| 0.022 m/s). ``gpu-paper``'s 115 updates walk but crouch;
# ``auto`` picks ``gpu-human`` on a GPU.
SIZE_PRESETS: dict[str, dict[str, Any]] = {
    # The paper's 15 M steps on one GPU with the paper's minibatch of 256 transitions: the paper's number of
    # gradient steps (5 x 15 M / 256 = 293 k) and sample reuse; 8192 envs x 16 steps (256 = 16 segments of 16
    # steps for the LSTMs), 115 updates.
    "gpu-paper": dict(total_env_steps=15_000_000, num_envs=8192, unroll_length=16, minibatch_size=256),
    # Throughput-oriented: 8192 envs x 20 steps = 163 840 samples / update (92 updates) in 32 minibatches of
    # 5120 per epoch (the paper's 32 minibatches per epoch, each 20x larger): 20x fewer gradient steps than the
    # paper; it learns too slowly for 15 M steps (docs/training/README.md).
    "gpu": dict(total_env_steps=15_000_000, num_envs=8192, unroll_length=20, minibatch_size=5120),
    # The shipped CPU policy's recipe: 256 envs x 20 steps, the paper's minibatch, 6 M steps (about an hour on
    # a 2-core CPU).
    "cpu": dict(total_env_steps=6_000_000, num_envs=256, unroll_length=20, minibatch_size=256),
    # The GPU recipe that imitates (the default on a GPU; measurements in docs/training/README.md): the paper's
    # minibatch and 15 M steps with 2-step unrolls, 8192 x 2 = 16 384 samples per update (2x the paper's
    # horizon), 916 updates where gpu-paper has 115, the same total of gradient steps; with the reward
    # changes of SIZE_PRESET_ENV.
    "gpu-human": dict(total_env_steps=15_000_000, num_envs=8192, unroll_length=2, minibatch_size=256),
    # A run of a few minutes on a 2-core CPU (compilation included); it does not learn to walk.
    "cpu-smoke": dict(total_env_steps=40 * 32 * 16, num_envs=32, unroll_length=16, minibatch_size=128),
}
SIZE_PRESET_RUN = {"gpu": dict(checkpoint_every_updates=25), "gpu-paper": dict(checkpoint_every_updates=25),
                   "gpu-human": dict(checkpoint_every_updates=229),
                   "cpu": dict(checkpoint_every_updates=20), "cpu-smoke": dict(checkpoint_every_updates=10)}
# Biped environment overrides a preset brings (applied before the configuration's own and the run's):
# ``gpu-human`` departs from the paper's imitation weights (hip, knee, ankle 0.75 / 0.75 / 0.25) and adds the
# torso-upright term (not in the paper). At the paper's weights the 2-step-unroll recipes missed the walk
# test's imitation limits in 4 of 4 seeds (the ankle in 3); ankle 0.5 alone passed 2 of 3 seeds and hip / knee
# 1.25 with it 2 of 3, the failures leaning back (torso 5.2 and 9.3 deg). The torso term keeps the trunk up:
# at 0.5 it passed 4 of 7 seeds (three by the ankle), at 0.25 5 of 6 with a Table 1 at least level on every
# column. With the imitation weights raised, the paper's speed term (0.6) left the policies short of the
# command (velocity MSE 0.015 over six seeds); at 1.0 it fell 2.5-fold, to 0.006, with the imitation kept
# (5 of 6 seeds; docs/training/README.md).
SIZE_PRESET_ENV = {"gpu-human": {"reward.imitation_pos_weights": [1.25, 1.25, 0.5], "reward.torso_pitch_weight": 0.25,
                                 "reward.speed_weight": 1.0}}


def parse_env_override(item: str) -> tuple[str, Any]:
    """``PATH=VALUE`` (the CLIs' ``--env-override``: a config path such as ``reward.speed_weight``, or a name of
    the flat layout) -> (PATH, VALUE parsed as JSON, else the string)."""
    if "=" not in item:
        raise ValueError(f"--env-override {item!r}: expected PATH=VALUE (e.g. reward.speed_weight=0.6)")
    k, v = item.split("=", 1)
    try:
        return k.strip(), json.loads(v)
    except json.JSONDecodeError:
        return k.strip(), v


# A variant name: a configuration of CONFIGS with environment overrides of its own, "NAME+PATH=VALUE[+PATH=VALUE]"
# (e.g. "config1+reward.contact_weight=0.6"); the whole string is the run's name (a population member's directory).
VARIANT_SEP = "+"


def split_variant(name: str) -> tuple[str, dict[str, Any]]:
    """``"config1+reward.contact_weight=0.6"`` -> ``("config1", {"reward.contact_weight": 0.6})``; a plain
    configuration name -> ``(name, {})``. A ``+`` inside a value (``1e+3``) stays in the value: a new override
    starts only at a ``+`` followed by ``PATH=``. Values are parsed as ``--env-override`` values are."""
    if "/" in name or "\\" in name or any(ch.isspace() for ch in name):
        raise ConfigError(f"configuration name {name!r}: no '/', '\\' or spaces (it names the run's directory)")
    base, *parts = name.split(VARIANT_SEP)
    items: list[str] = []
    for part in parts:
        if items and "=" not in part:
            items[-1] += VARIANT_SEP + part
        else:
            items.append(part)
    over: dict[str, Any] = {}
    for item in items:
        if "=" not in item or not item.split("=", 1)[0]:
            raise ConfigError(f"configuration {name!r}: {item!r} is not PATH=VALUE (expected NAME+PATH=VALUE, "
                              f"e.g. config1+reward.contact_weight=0.6)")
        k, v = parse_env_override(item)
        if k in over:
            raise ConfigError(f"configuration {name!r} sets {k!r} twice")
        over[k] = v
    return base, over


def dir_name(name: str) -> str:
    """The directory name of a configuration or variant: the name with a list value's brackets written as
    parentheses (``config1+reward.imitation_pos_weights=(0.75,0.75,0.5)``), since the checkpoint store cannot
    open paths holding "[" or "]" (``checkpoint.UNSAFE_PATH_CHARS``)."""
    return name.replace("[", "(").replace("]", ")")


def describe(name: str) -> str:
    """A configuration's (or variant's) one-line description."""
    base, over = split_variant(name)
    desc = CONFIGS[base][2] if base in CONFIGS else base
    return desc + "".join(f"; {k}={v!r}" for k, v in over.items())


def make_config(name: str = "config1", preset: str | None = None, env: str = "biped",
                env_overrides: dict | None = None, ppo_overrides: dict | None = None,
                network_overrides: dict | None = None, **run_overrides) -> TrainConfig:
    """Build a TrainConfig from a configuration/ablation name (or a variant name, ``split_variant``), a size
    preset and explicit overrides. Environment overrides apply in the order: the preset's (``SIZE_PRESET_ENV``,
    biped only), then the configuration's own (a field a configuration names keeps its value under every preset),
    then ``env_overrides``, then the variant's."""
    base, variant_over = split_variant(name)
    if base not in CONFIGS:
        raise ConfigError(f"unknown configuration {base!r}" + (f" in {name!r}" if variant_over else "")
                          + f"; known: {', '.join(CONFIGS)} (a variant: NAME+PATH=VALUE)")
    if preset is not None and preset not in SIZE_PRESETS:
        raise ConfigError(f"unknown preset {preset!r}; known: {', '.join(SIZE_PRESETS)}")
    network, env_over, _ = CONFIGS[base]
    ppo_kw = dict(SIZE_PRESETS.get(preset, {}))
    ppo_kw.update(ppo_overrides or {})
    bad = set(ppo_kw) - {f.name for f in dataclasses.fields(PPOConfig)}
    if bad:
        raise ConfigError(f"unknown PPO option(s) {sorted(bad)}")
    net_kw = dict(network_overrides or {})
    bad = set(net_kw) - {f.name for f in dataclasses.fields(NetworkConfig)}
    if bad:
        raise ConfigError(f"unknown network option(s) {sorted(bad)}")
    run_kw = dict(SIZE_PRESET_RUN.get(preset, {}))
    run_kw.update(run_overrides)
    bad = set(run_kw) - {f.name for f in dataclasses.fields(TrainConfig)}
    if bad:
        raise ConfigError(f"unknown run option(s) {sorted(bad)}")
    eo = dict(SIZE_PRESET_ENV.get(preset, {})) if env == "biped" else {}
    eo.update(env_over)
    eo.update(env_overrides or {})
    eo.update(variant_over)
    cfg = TrainConfig(name=name, env=env, env_overrides=eo,
                      network=dataclasses.replace(network, **net_kw),
                      ppo=PPOConfig(**ppo_kw), **run_kw)
    return cfg


def cpu_safe_cholesky(cfg: TrainConfig, backend: str, num_devices: int = 1, log=print) -> TrainConfig:
    """``cfg`` with ``solver.cholesky=unrolled`` when MJX's LAPACK solves could hang this run on a CPU
    (``mjx_solver.lapack_batch_can_hang``) and ``env_overrides`` choose no Cholesky (``log`` says so);
    otherwise ``cfg`` itself. Recorded like any override; the same dynamics to float32 rounding."""
    from mjx_biped import mjx_solver   # jax and MJX: imported only when a config is resolved for a backend

    has_solver = any(f.name == "solver" for f in dataclasses.fields(registry.config_class(cfg.env)))
    if not has_solver or "solver.cholesky" in cfg.env_overrides:    # env_overrides are paths (TrainConfig)
        return cfg
    per_device = cfg.ppo.num_envs // max(1, num_devices)
    if not mjx_solver.lapack_batch_can_hang(backend, per_device):
        return cfg
    log(f"note: {per_device} environments per CPU device: MJX's LAPACK Cholesky solves can hang at more than "
        f"{mjx_solver.CPU_LAPACK_SAFE_BATCH} with this jax; using --env-override solver.cholesky=unrolled")
    return dataclasses.replace(cfg, env_overrides={**cfg.env_overrides, "solver.cholesky": "unrolled"})


# ------------------------------------------------------------------------------------------- validation
def _check_schedule(s: Schedule, what: str):
    if not isinstance(s, Schedule):
        raise ConfigError(f"{what} must be a Schedule, got {s!r}")
    if s.kind not in Schedule.KINDS:
        raise ConfigError(f"{what}: unknown schedule kind {s.kind!r}; known: {', '.join(Schedule.KINDS)}")
    if s.kind != "constant" and s.end is None:
        raise ConfigError(f"{what}: schedule kind {s.kind!r} needs an end value")
    for v in (s.start, s.end):
        if v is not None and (not math.isfinite(v) or v < 0):
            raise ConfigError(f"{what}: values must be finite and >= 0, got {s}")


def validate(cfg: TrainConfig, num_devices: int = 1) -> None:
    """Raise ConfigError on any bad value or impossible combination, the environment config that
    ``env_overrides`` builds included (the environment's config class is imported; nothing is compiled)."""
    n, p = cfg.network, cfg.ppo
    try:
        registry.canonical_name(cfg.env)
    except ValueError as e:
        raise ConfigError(str(e)) from None
    if n.kind not in NetworkConfig.KINDS:
        raise ConfigError(f"unknown network kind {n.kind!r}; known: {', '.join(NetworkConfig.KINDS)}")
    if n.action_distribution not in NetworkConfig.DISTRIBUTIONS:
        raise ConfigError(f"unknown action distribution {n.action_distribution!r}; "
                          f"known: {', '.join(NetworkConfig.DISTRIBUTIONS)}")
    if n.activation not in NetworkConfig.ACTIVATIONS:
        raise ConfigError(f"unknown activation {n.activation!r}; known: {', '.join(NetworkConfig.ACTIVATIONS)}")
    if n.kernel_init not in NetworkConfig.INITS:
        raise ConfigError(f"unknown kernel_init {n.kernel_init!r}; known: {', '.join(NetworkConfig.INITS)}")
    if any(int(h) < 1 for h in n.policy_hidden + n.value_hidden):
        raise ConfigError(f"hidden layer sizes must be >= 1: {n.policy_hidden}, {n.value_hidden}")
    if not isinstance(n.sequence_unroll, int) or isinstance(n.sequence_unroll, bool) or n.sequence_unroll < 1:
        raise ConfigError(f"network.sequence_unroll must be an integer >= 1, got {n.sequence_unroll!r}")
    if n.kind == "lstm" and n.lstm_size < 1:
        raise ConfigError("an lstm network needs lstm_size >= 1")
    if n.kind == "mlp" and n.lstm_size:
        raise ConfigError("lstm_size is set but the network kind is mlp")
    if not n.init_std > 0:
        raise ConfigError(f"init_std must be > 0, got {n.init_std}")

    for k in ("total_env_steps", "num_envs", "unroll_length", "minibatch_size", "num_epochs"):
        v = getattr(p, k)
        if not isinstance(v, int) or isinstance(v, bool) or v < 1:
            raise ConfigError(f"{k} must be a positive integer, got {v!r}")
    _check_schedule(p.learning_rate, "learning_rate")
    _check_schedule(p.entropy_coef, "entropy_coef")
    if p.learning_rate.start <= 0:
        raise ConfigError("learning_rate must start > 0")
    if not 0 < p.clip_epsilon < 1:
        raise ConfigError(f"clip_epsilon must be in (0, 1), got {p.clip_epsilon}")
    if not 0 < p.discount <= 1:
        raise ConfigError(f"discount must be in (0, 1], got {p.discount}")
    if not 0 <= p.gae_lambda <= 1:
        raise ConfigError(f"gae_lambda must be in [0, 1], got {p.gae_lambda}")
    if p.vf_coef < 0 or p.reward_scaling <= 0 or p.adam_eps <= 0:
        raise ConfigError("vf_coef must be >= 0, reward_scaling and adam_eps > 0")
    if p.max_grad_norm is not None and p.max_grad_norm <= 0:
        raise ConfigError("max_grad_norm must be > 0 or None")
    if p.target_kl is not None and p.target_kl <= 0:
        raise ConfigError("target_kl must be > 0 or None")
    if p.advantage not in PPOConfig.ADVANTAGES:
        raise ConfigError(f"unknown advantage {p.advantage!r}; known: {', '.join(PPOConfig.ADVANTAGES)}")
    if p.episode_length is not None and p.episode_length < 1:
        raise ConfigError("episode_length must be >= 1 or None")

    batch = p.samples_per_update
    if p.minibatch_size > batch:
        raise ConfigError(f"minibatch_size {p.minibatch_size} is larger than the batch of one update "
                          f"(num_envs x unroll_length = {p.num_envs} x {p.unroll_length} = {batch})")
    if batch % p.minibatch_size:
        raise ConfigError(f"minibatch_size {p.minibatch_size} does not divide the batch of one update "
                          f"({p.num_envs} x {p.unroll_length} = {batch})")
    if p.num_envs % num_devices:
        raise ConfigError(f"num_envs {p.num_envs} is not divisible by the {num_devices} local devices")
    if p.minibatch_size % num_devices:
        raise ConfigError(f"minibatch_size {p.minibatch_size} is not divisible by the {num_devices} local devices")
    if n.recurrent:
        if p.minibatch_size % p.unroll_length:
            raise ConfigError(f"recurrent networks train on whole unroll segments: minibatch_size "
                              f"{p.minibatch_size} must be a multiple of unroll_length {p.unroll_length}")
        segs = p.minibatch_size // p.unroll_length
        if segs % num_devices:
            raise ConfigError(f"{segs} segments per minibatch do not split over {num_devices} devices")
    if cfg.checkpoint_every_updates < 0 or cfg.log_every_updates < 1 or cfg.keep_checkpoints < 1:
        raise ConfigError("checkpoint_every_updates must be >= 0 (0: only at the end), log_every_updates and "
                          "keep_checkpoints >= 1")
    if not isinstance(cfg.env_overrides, dict):
        raise ConfigError("env_overrides must be a dict")
    try:   # the environment config these overrides build (unknown fields and bad values named)
        registry.make_config(cfg.env, config_overrides=cfg.env_overrides)
    except (ValueError, TypeError) as e:
        raise ConfigError(f"configuration {cfg.name!r}: environment config: {e}") from None
