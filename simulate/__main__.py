import sys

from simulate.entry import main

sys.exit(main())
