"""Training resets (no terrain arguments) of the plane env and of the rough-training env at rough_fraction 1e-6,
same keys: do the drawn episodes (command, ramp, phase, initial state, observation) agree?"""
import numpy as np, jax
from mjx_biped import registry
from mjx_biped.eval import policy as P
pol = P.load("assets/checkpoints/config1_cpu_6M")
base = dict(pol.config.env_overrides)
keys = jax.random.split(jax.random.PRNGKey(7), 512)
res = {}
for kind, over in {"plane": {}, "noisy": {"terrain.kind": "noisy", "terrain.rough_fraction": 1e-6}}.items():
    env = registry.load("biped", config=registry.make_config("biped", config_overrides={**base, **over}))
    s = jax.jit(jax.vmap(env.reset))(keys)
    res[kind] = s
a, b = res["plane"], res["noisy"]
for k in ("ramp_rad", "speed_cmd_mps", "phase", "terrain_amplitude_m"):
    print(k, float(np.abs(np.asarray(a.info[k]) - np.asarray(b.info[k])).max()) if k in a.info else "n/a plane",
          "range plane", (float(np.min(a.info[k])), float(np.max(a.info[k]))) if k in a.info else "",
          "noisy", (float(np.min(b.info[k])), float(np.max(b.info[k]))))
print("qpos", float(np.abs(np.asarray(a.pipeline_state.qpos) - np.asarray(b.pipeline_state.qpos)).max()))
print("qvel", float(np.abs(np.asarray(a.pipeline_state.qvel) - np.asarray(b.pipeline_state.qvel)).max()))
print("obs", float(np.abs(np.asarray(a.obs) - np.asarray(b.obs)).max()))
