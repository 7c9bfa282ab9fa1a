"""A checkpoint written on one device loads for evaluation on another: population members exported on a GPU
store their arrays with a ``cuda:0`` single-device sharding, which a CPU-only process must still read."""

from __future__ import annotations

import json

import jax.numpy as jnp
import numpy as np
import pytest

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
