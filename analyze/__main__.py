import sys

from analyze.entry import main

sys.exit(main())
