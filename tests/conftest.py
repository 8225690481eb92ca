import os
import sys
from pathlib import Path

# Runs of the suite run in their own processes; tests/test_server.py and the quick study
# start servers of their own (sphlab.launch), in temporary server directories.
os.environ["SPHLAB_SERVER"] = "off"

sys.path.insert(0, str(Path(__file__).parent))
