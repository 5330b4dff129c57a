"""vsc_ros: table look-up (TVSC) and integral (IVSC) variable structure control for robot arms."""
__version__ = "0.1.0"

import os as _os
import sys as _sys

# ament_index_python (used to find share/vsc_ros and message definitions) needs AMENT_PREFIX_PATH.
# A sourced ROS install sets it; in a pip venv the prefix is the venv itself.
_os.environ.setdefault("AMENT_PREFIX_PATH", _sys.prefix)
