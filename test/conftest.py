import os
import sys

# The ROS wheels' ament_index needs AMENT_PREFIX_PATH; the project sets it, never the user.
os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)
