"""Diagnostic: config1_cpu_6M rolled deterministically on the plane env and on the noisy env at amplitude 0
(explicit terrain args), same keys / speeds / ramps / phases; per-step differences of obs, reward terms, qpos."""
import numpy as np, jax, jax.numpy as jnp
from mjx_biped import registry
from mjx_biped.eval import policy as P
from mjx_biped.env.observation import OBS_SLICES
pol = P.load("assets/checkpoints/config1_cpu_6M")
base = dict(pol.config.env_overrides)
envs = {}
for kind, over in {"plane": {}, "noisy": {"terrain.kind": "noisy", "terrain.rough_fraction": 1e-6}}.items():
    cfg = registry.make_config("biped", config_overrides={**base, **over})
    envs[kind] = registry.load("biped", config=cfg)
n, steps = 8, 300
keys = jax.random.split(jax.random.PRNGKey(3), n)
speeds = jnp.linspace(0.6, 1.8, n); ramps = jnp.deg2rad(jnp.array([0., 3., -3., 5., -5., 0., 2., -2.]))
phases = jnp.linspace(0, 0.9, n)
apply = pol.apply_fn()
out = {}
for kind, env in envs.items():
    if kind == "plane":
        reset = jax.jit(jax.vmap(lambda k, v, r, ph: env.reset(k, speed_mps=v, ramp_rad=r, phase=ph)))
        s = reset(keys, speeds, ramps, phases)
    else:
        tid = env._default_terrain_id
        reset = jax.jit(jax.vmap(lambda k, v, r, ph: env.reset(k, speed_mps=v, ramp_rad=r, phase=ph, terrain_id=tid,
                                                                terrain_amplitude_m=0.0)))
        s = reset(keys, speeds, ramps, phases)
    step = jax.jit(jax.vmap(env.step))
    carry = pol.nets.initial_carry(n)
    rec = {"obs": [], "q": [], "rew": [], "done": [], "terms": []}
    for t in range(steps):
        carry, a = apply(pol.normalizer, pol.params, carry, s.obs, jnp.zeros(n))
        s = step(s, a)
        rec["obs"].append(np.asarray(s.obs)); rec["q"].append(np.asarray(s.pipeline_state.qpos))
        rec["rew"].append(np.asarray(s.reward)); rec["done"].append(np.asarray(s.done))
        rec["terms"].append({k: np.asarray(v) for k, v in s.metrics.items() if k.startswith("reward/")})
    out[kind] = rec
a, b = out["plane"], out["noisy"]
for t in (0, 1, 5, 20, 50, 100, 200, 299):
    do = np.abs(a["obs"][t] - b["obs"][t]).max(axis=0)
    worst = {name: float(do[sl].max()) for name, sl in OBS_SLICES.items()}
    print(t, "qpos", float(np.abs(a["q"][t]-b["q"][t]).max()), "rew", float(np.abs(a["rew"][t]-b["rew"][t]).max()),
          "done", int(a["done"][t].sum()), int(b["done"][t].sum()), {k: round(v, 4) for k, v in worst.items() if v > 1e-4})
    print("   terms", {k: round(float(np.abs(a["terms"][t][k]-b["terms"][t][k]).max()), 4) for k in a["terms"][t]})
print("mean reward plane", np.mean(a["rew"]), "noisy", np.mean(b["rew"]))
for k in a["terms"][0]:
    print(k, round(float(np.mean([x[k] for x in a["terms"]])), 4), round(float(np.mean([x[k] for x in b["terms"]])), 4))
