"""python -m dvanet.ros: the same as the console script dvanet-ros."""
import sys

from . import main

sys.exit(main())
