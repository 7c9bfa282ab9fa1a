"""Multi-device training on CPU: XLA_FLAGS=--xla_force_host_platform_device_count=2 in a subprocess.

With the whole batch as one minibatch the split over devices must not change the result: the rollout's
randomness is drawn per environment independently of the split, gradients are averaged over devices and
advantages normalised over the global minibatch. So 2 devices == 1 device, for the MLP and the LSTM and for a
population of two configurations (each member's environments split over the devices); the parameters on the
two devices are identical.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

SCRIPT = textwrap.dedent("""
    import json, jax, numpy as np
    from mjx_biped.ppo import make_config, trainer
    assert len(jax.devices()) == 2, jax.devices()
    out = {}
    for name, net in (("config1", dict(policy_hidden=(32, 32), value_hidden=(32, 32))),
                      ("config2", dict(lstm_size=8, policy_hidden=(16,), value_hidden=(16,)))):
        cfg = make_config(name, env="toy", network_overrides=net,
                          ppo_overrides=dict(total_env_steps=8 * 4 * 3, num_envs=8, unroll_length=4,
                                             minibatch_size=32, num_epochs=2))
        res = {}
        for nd in (1, 2):
            tr, ts, hist = trainer.train(cfg, None, devices=jax.devices()[:nd], progress_line=False)
            leaves = jax.tree.leaves((ts.params, ts.normalizer.mean, ts.normalizer.std))
            res[nd] = dict(leaves=[np.asarray(x) for x in leaves], hist=hist,
                           env_sharding=str(jax.tree.leaves(ts.env_state)[0].sharding))
            if nd == 2:
                x = jax.tree.leaves(ts.params)[0]
                shards = [np.asarray(s.data) for s in x.addressable_shards]
                res["replicas_equal"] = bool(len(shards) == 2 and np.array_equal(shards[0], shards[1]))
                res["env_shards"] = len(jax.tree.leaves(ts.env_state)[0].addressable_shards)
        diff = max(float(np.max(np.abs(a - b))) for a, b in zip(res[1]["leaves"], res[2]["leaves"]))
        moved = max(float(np.max(np.abs(a))) for a in res[2]["leaves"])
        out[name] = dict(max_param_diff=diff, max_param=moved, replicas_equal=res["replicas_equal"],
                         env_shards=res["env_shards"], env_sharding=res[2]["env_sharding"],
                         loss_1=[h["total_loss"] for h in res[1]["hist"]],
                         loss_2=[h["total_loss"] for h in res[2]["hist"]],
                         reward_1=[h["reward_per_step"] for h in res[1]["hist"]],
                         reward_2=[h["reward_per_step"] for h in res[2]["hist"]])
    # a population (two configurations, one program): each member's environments split over the devices
    import dataclasses
    small = dict(network_overrides=dict(policy_hidden=(32, 32), value_hidden=(32, 32)),
                 ppo_overrides=dict(total_env_steps=8 * 4 * 3, num_envs=8, unroll_length=4, minibatch_size=32,
                                    num_epochs=2))
    members = [make_config("config1", env="toy", **small),
               dataclasses.replace(make_config("decay05", env="toy", **small), seed=1)]
    pop = {}
    for nd in (1, 2):
        tr, ts, hist = trainer.train(members, None, devices=jax.devices()[:nd], progress_line=False)
        pop[nd] = [np.asarray(x) for x in jax.tree.leaves((ts.params, ts.normalizer.mean))]
        if nd == 2:
            out["population_env_shards"] = len(jax.tree.leaves(ts.env_state)[0].addressable_shards)
            out["population_members"] = int(jax.tree.leaves(ts.params)[0].shape[0])
    out["population_max_param_diff"] = max(float(np.max(np.abs(a - b))) for a, b in zip(pop[1], pop[2]))
    print("RESULT " + json.dumps(out))
""")


def test_two_devices_equal_one_device():
    flags = (os.environ.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=2").strip()
    env = dict(os.environ, XLA_FLAGS=flags, JAX_PLATFORMS="cpu",
               PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    r = subprocess.run([sys.executable, "-c", SCRIPT], cwd=ROOT, env=env, capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stderr[-4000:]
    line = [l for l in r.stdout.splitlines() if l.startswith("RESULT ")][-1]
    out = json.loads(line[len("RESULT "):])
    assert out.pop("population_env_shards") == 2 and out.pop("population_members") == 2
    assert out.pop("population_max_param_diff") < 1e-4
    for name, o in out.items():
        assert o["replicas_equal"], name
        assert o["env_shards"] == 2, name          # environments are split over the devices
        assert o["max_param"] > 0
        assert o["max_param_diff"] < 1e-4, (name, o["max_param_diff"])
        assert len(o["loss_1"]) == 3
        for a, b in zip(o["loss_1"] + o["reward_1"], o["loss_2"] + o["reward_2"]):
            assert abs(a - b) <= 1e-4 * max(1.0, abs(a)), (name, a, b)
