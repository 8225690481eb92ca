"""Send a script's stdout and stderr to the rule's log file (imported first by each script)."""

import sys


def redirect(snakemake):
    if snakemake.log:
        handle = open(snakemake.log[0], "w", buffering=1)  # noqa: SIM115 - lives with the job
        sys.stdout = sys.stderr = handle
