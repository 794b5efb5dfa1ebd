"""hapticlog: few-shot force-based motions from demonstration.

The subpackages are the pipeline's stages, each importing only the ones below it:
cli -> study -> viz / replay -> train -> record -> outputs / scale -> dataset / mcap -> robots ->
the shared leaves (docs/architecture.md; tests/test_architecture.py checks it). The shared leaves
stay here at the top level rather than in a `core/` package: small modules that every stage imports
(errors: the one error type; log: progress and notices through `logging`; workspace: the table
geometry; episode: the episode schema and frame counts; sponges: the sponge model and grid; limits:
the safety and hard limits, free of numpy for the CLI's option defaults; plausibility: the value
limits every import and read applies; lerobot_version: the LeRobot release the plugins were written
for), so one more folder level would lengthen every import and explain nothing.
"""

import logging as _logging
from typing import Any

# torchcodec cannot load without FFmpeg; LeRobot then logs a long traceback when its dataset
# modules are imported and falls back to PyAV. hapticlog decodes no video: keep it quiet.
_logging.getLogger("lerobot.utils.import_utils").setLevel(_logging.ERROR)


_LAZY = {"generate_motion": "hapticlog.train.inference"}


def __getattr__(name: str) -> Any:  # the lazily imported attribute, whatever it is
    # Lazy so `import hapticlog` stays light (no torch / lerobot until a model is used).
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'hapticlog' has no attribute {name!r}")
