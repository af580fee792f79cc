"""The synthetic operator: full sessions with no hardware, deterministic per seed.

`generate(config, writer)` writes a session; `SyntheticStream(config).read(s)` streams one live;
`write_benchmark_preset(dir)` writes the standard train / held-out benchmark set.
"""

from dexemg_cli.synth.config import BLOCKS, SynthConfig, load_synth_config
from dexemg_cli.synth.generate import SyntheticStream, generate, session_metadata
from dexemg_cli.synth.motion import GRASP_PHASES, OBJECT_CATEGORIES
from dexemg_cli.synth.preset import BENCHMARK_PRESET, write_benchmark_preset

__all__ = [
    "BENCHMARK_PRESET",
    "BLOCKS",
    "GRASP_PHASES",
    "OBJECT_CATEGORIES",
    "SynthConfig",
    "SyntheticStream",
    "generate",
    "load_synth_config",
    "session_metadata",
    "write_benchmark_preset",
]
