"""`python -m te_planner --ros-args ...` starts the node."""

import sys

from te_planner.node import main

sys.exit(main())
