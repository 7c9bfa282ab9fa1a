"""The jittable gait reference the environment calls.

``gen = load_default()`` loads the shipped generator (``assets/gait/generator.msgpack``). Then, all pure jnp,
vmappable and differentiable:

* ``coefficients(gen, speed_mps, leg_lengths_m) -> (re, im, period_s)``: one network evaluation;
* ``period_s(gen, speed_mps, leg_lengths_m)``: the gait-cycle duration at that speed (the data's cadence);
* ``reference(gen, speed_mps, leg_lengths_m, phase) -> (q_ref[6], qdot_ref[6])``: angles (rad) and their
  analytic time derivative (rad/s) at ``phase`` (cycles; 0 = right foot strike, period 1), in the gait
  order and robot convention of ``mjx_biped.gait.conventions``;
* ``advance_phase(phase, period_s, dt_s)``: the phase ``dt_s`` later, wrapped to [0, 1).

The phase is advanced by the environment at the cadence of the *current* commanded speed, so a change of
speed changes the stepping rate and the cycle shape smoothly without a jump in the reference.
``leg_lengths_m`` is ``[..., 2]`` = (right, left).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import flax.serialization
import jax
import jax.numpy as jnp
import numpy as np

from mjx_biped import ASSETS_DIR
from mjx_biped.gait import fourier
from mjx_biped.gait.generator import GeneratorConfig, GeneratorMLP, Standardiser, decode_output, network_inputs

DEFAULT_GENERATOR = ASSETS_DIR / "gait" / "generator.msgpack"


@jax.tree_util.register_pytree_node_class
@dataclasses.dataclass(frozen=True, eq=False)
class Generator:
    """A trained generator: parameters and output statistics (pytree leaves), architecture (static)."""
    params: dict
    stats: Standardiser
    config: GeneratorConfig
    metadata: dict = dataclasses.field(default_factory=dict)

    def tree_flatten(self):
        stats = {f.name: getattr(self.stats, f.name) for f in dataclasses.fields(Standardiser)}
        return (self.params, stats), (self.config, json.dumps(self.metadata, sort_keys=True))

    @classmethod
    def tree_unflatten(cls, aux, children):
        config, meta = aux
        return cls(children[0], Standardiser(**children[1]), config, json.loads(meta))

    @property
    def module(self) -> GeneratorMLP:
        return GeneratorMLP(self.config.hidden_layers, self.config.width, self.config.activation)

    def save(self, path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        blob = flax.serialization.msgpack_serialize({
            "params": jax.tree.map(np.asarray, self.params), "stats": self.stats.to_dict(),
            "config": json.dumps(dataclasses.asdict(self.config)), "metadata": json.dumps(self.metadata)})
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_bytes(blob)
        tmp.replace(path)
        return path

    @classmethod
    def load(cls, path) -> "Generator":
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"generator file {str(path)!r} does not exist "
                                    f"(train one with `python -m mjx_biped.gait.train`)")
        try:
            d = flax.serialization.msgpack_restore(path.read_bytes())
            return cls(params=jax.tree.map(jnp.asarray, d["params"]), stats=Standardiser.from_dict(d["stats"]),
                       config=GeneratorConfig(**json.loads(d["config"])), metadata=json.loads(d["metadata"]))
        except (KeyError, ValueError, TypeError) as e:
            raise ValueError(f"{str(path)!r} is not a generator file: {e}") from e


def load_default() -> Generator:
    return Generator.load(DEFAULT_GENERATOR)



def coefficients(gen: Generator, speed_mps, leg_lengths_m):
    legs = jnp.asarray(leg_lengths_m)
    out = gen.module.apply({"params": gen.params}, network_inputs(speed_mps, legs[..., 0], legs[..., 1]))
    return decode_output(out, gen.stats)


def period_s(gen: Generator, speed_mps, leg_lengths_m):
    return coefficients(gen, speed_mps, leg_lengths_m)[2]


def reference(gen: Generator, speed_mps, leg_lengths_m, phase):
    re, im, period = coefficients(gen, speed_mps, leg_lengths_m)
    q, dq_dphase = fourier.evaluate(re, im, phase)
    return q, dq_dphase / period[..., None]


def cycle(gen: Generator, speed_mps, leg_lengths_m):
    """The generated cycle at the 32 sample phases ``[..., 32, 6]`` and its period (s)."""
    re, im, period = coefficients(gen, speed_mps, leg_lengths_m)
    return fourier.decode(re, im), period


def advance_phase(phase, period, dt_s):
    return jnp.mod(phase + dt_s / period, 1.0)
