import sys

from sphlab.launch import main

sys.exit(main())
