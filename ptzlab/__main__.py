import sys

from ptzlab.cli import main

sys.exit(main())
