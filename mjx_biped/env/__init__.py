"""The MJX walking environment (Brax Env API): config, observation layout, reward terms, environment."""

from mjx_biped.env.config import EnvConfig, REWARD_PRESETS
from mjx_biped.env.observation import OBS_LAYOUT, OBS_SIZE, OBS_SLICES
from mjx_biped.env.biped import BipedEnv, LinearFeedback

__all__ = ["BipedEnv", "LinearFeedback", "EnvConfig", "REWARD_PRESETS", "OBS_LAYOUT", "OBS_SIZE", "OBS_SLICES"]
