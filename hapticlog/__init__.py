"""hapticlog: few-shot force-based motions from demonstration."""

import logging as _logging

# torchcodec cannot load without FFmpeg; LeRobot then logs a long traceback when its dataset
# modules are imported and falls back to PyAV. hapticlog decodes no video: keep it quiet.
_logging.getLogger("lerobot.utils.import_utils").setLevel(_logging.ERROR)
