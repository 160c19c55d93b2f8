import sys

from quadrig.cli import main

sys.exit(main())
