import sys

from analyze.startup import analyze

sys.exit(analyze())
