import sys

from sphlab.cli import main

sys.exit(main())
