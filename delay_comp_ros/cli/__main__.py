"""``python -m delay_comp_ros.cli``."""

import sys

from . import main

sys.exit(main())
