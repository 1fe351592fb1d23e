"""PyTorch twin of hilewm's LeWM / Hi-LeWM: the upstream module tree and state_dict names,
planning rollouts with the semantics of docs/models.md, and safetensors export/import."""
from .config import ModelConfig, ConfigError, preset, lewm_pusht, hilewm_pusht, tiny
from .models import LeWM, HiJEPA, build, terminal_cost
from .export import save_model, load_model, read_config, randomize_, canonical_key, v5_key

__all__ = [
    "ModelConfig", "ConfigError", "preset", "lewm_pusht", "hilewm_pusht", "tiny",
    "LeWM", "HiJEPA", "build", "terminal_cost",
    "save_model", "load_model", "read_config", "randomize_", "canonical_key", "v5_key",
]
