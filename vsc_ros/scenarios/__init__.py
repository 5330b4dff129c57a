from vsc_ros.scenarios.factories import *  # noqa: F401,F403  (temporary, split below)
from vsc_ros.scenarios.factories import _ACTS_ONLY_WHEN, _FROM_TABLE_FILE  # noqa: F401
