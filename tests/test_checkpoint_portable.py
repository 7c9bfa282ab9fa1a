"""A checkpoint written on one device loads for evaluation on another: population members exported on a GPU
store their arrays with a ``cuda:0`` single-device sharding, which a CPU-only process must still read."""

from __future__ import annotations

import json
import warnings
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import struct

from mjx_biped.ppo import checkpoint


def test_restore_params_ignores_the_device_the_checkpoint_was_written_on(tmp_path):
    state = {"normalizer": {"mean": jnp.arange(3, dtype=jnp.float32)}, "params": {"w": jnp.ones((2, 2))}}
    path = checkpoint.save(tmp_path, 7, state, {"name": "config1"})
    sharding_file = path / "state" / "_sharding"
    shardings = json.loads(sharding_file.read_text())
    assert shardings   # orbax records a sharding per array
    # what a GPU process writes for arrays on its first card (no such device here)
    gpu = json.dumps({"sharding_type": "SingleDeviceSharding", "device_str": "cuda:0"})
    sharding_file.write_text(json.dumps({k: gpu for k in shardings}))
    arrays, config, step = checkpoint.restore_params(tmp_path)
    assert step == 7 and config == {"name": "config1"}
    np.testing.assert_array_equal(arrays["normalizer"]["mean"], [0.0, 1.0, 2.0])
    np.testing.assert_array_equal(arrays["params"]["w"], np.ones((2, 2)))


def test_a_variant_directory_round_trips_and_a_bracketed_path_is_refused(tmp_path):
    """A variant with a list value (``reward.imitation_pos_weights=[...]``) names its member directory with
    parentheses, where a checkpoint saves and restores; a path holding "[" is refused before anything is
    written, since Orbax writes a checkpoint there that it cannot open."""
    from mjx_biped.ppo import configs, population
    cfg = configs.make_config("config1+reward.imitation_pos_weights=[0.75,0.75,0.5]")
    assert cfg.env_overrides["reward.imitation_pos_weights"] == [0.75, 0.75, 0.5]
    member = population.member_dir(tmp_path, cfg)
    assert member.parent.name == "config1+reward.imitation_pos_weights=(0.75,0.75,0.5)"
    state = {"w": jnp.arange(4, dtype=jnp.float32)}
    checkpoint.save(member / "checkpoints", 3, state, {"name": cfg.name})
    arrays, config, step = checkpoint.restore_params(member / "checkpoints")
    assert step == 3 and config == {"name": cfg.name}
    np.testing.assert_array_equal(arrays["w"], [0.0, 1.0, 2.0, 3.0])
    bad = tmp_path / "w=[1]" / "checkpoints"
    with pytest.raises(ValueError, match=r"contains '\['.*cannot read back"):
        checkpoint.save(bad, 1, state, {})
    assert not bad.exists()


def test_a_checkpoint_without_a_newer_field_still_resumes(tmp_path):
    """A checkpoint written before a field joined the training state (here ``info["y"]``, as the environments'
    ``info["termination_cause"]`` did) restores every array it has, takes the new one from the target with a
    warning naming it; a shape that differs, or an array the target has no place for, is an error."""
    class Opt(NamedTuple):
        count: jax.Array
        mu: dict

    @struct.dataclass
    class State:
        a: jax.Array
        info: dict
        seq: tuple
        opt: Opt
        key: jax.Array
        empty: jax.Array

    def make(a, info, count=0):
        return State(a=a, info=info, seq=(jnp.ones(1), 2 * jnp.ones((2, 2))),
                     opt=Opt(jnp.int32(count), {"w": jnp.ones(4)}), key=jax.random.PRNGKey(count),
                     empty=jnp.zeros((0, 3)))

    old = make(jnp.arange(3.0), {"x": jnp.ones(2)}, count=5)
    checkpoint.save(tmp_path / "ck", 1, old, {"k": 1})
    back, config, step = checkpoint.restore(tmp_path / "ck", jax.tree.map(jnp.zeros_like, old))
    assert step == 1 and config == {"k": 1}
    for a, b in zip(jax.tree.leaves(back), jax.tree.leaves(old)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    newer = make(jnp.zeros(3), {"x": jnp.zeros(2), "y": jnp.full((), 7, jnp.int32)})
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        back, _, _ = checkpoint.restore(tmp_path / "ck", newer)
    assert any("has no info.y" in str(w.message) for w in caught)
    np.testing.assert_array_equal(back.a, [0.0, 1.0, 2.0])
    np.testing.assert_array_equal(back.info["x"], [1.0, 1.0])
    assert int(back.info["y"]) == 7 and int(back.opt.count) == 5
    np.testing.assert_array_equal(back.key, old.key)
    with pytest.raises(ValueError, match=r"a has shape \(3,\), the training state expects \(4,\)"):
        checkpoint.restore(tmp_path / "ck", make(jnp.zeros(4), {"x": jnp.zeros(2)}))
    with pytest.raises(ValueError, match="holds info.x, which the training state has no place for"):
        checkpoint.restore(tmp_path / "ck", make(jnp.zeros(3), {}))
