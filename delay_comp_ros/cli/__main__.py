"""``python -m delay_comp_ros.cli``."""

import sys

from delay_comp_ros.cli import main

sys.exit(main())
