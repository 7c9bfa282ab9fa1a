"""A checkpoint written on one device loads for evaluation on another: population members exported on a GPU
store their arrays with a ``cuda:0`` single-device sharding, which a CPU-only process must still read."""

from __future__ import annotations

import json

import jax.numpy as jnp
import numpy as np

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
