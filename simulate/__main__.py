import sys

from analyze.startup import simulate

sys.exit(simulate())
