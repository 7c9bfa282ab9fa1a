"""PPO on brax's Env API, owned training loop (see trainer.py): configs, networks, losses, rollout,
schedules, checkpoint, runlog, trainer; toy_env is a small stand-in environment for tests and benchmarks."""

from mjx_biped.ppo.configs import CONFIGS, SIZE_PRESETS, ConfigError, NetworkConfig, PPOConfig, Schedule, \
    TrainConfig, make_config, validate

__all__ = ["CONFIGS", "SIZE_PRESETS", "ConfigError", "NetworkConfig", "PPOConfig", "Schedule", "TrainConfig",
           "make_config", "validate"]
