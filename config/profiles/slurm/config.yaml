# SLURM profile: `snakemake --profile config/profiles/slurm`, run on the login node
# (in tmux or screen: it submits the jobs and waits for them).
# needs: pip install snakemake-executor-plugin-slurm (in the [workflow] extra)
executor: slurm
jobs: 100
latency-wait: 60
rerun-incomplete: true
retries: 2                      # a job killed at its time limit resumes from its checkpoint
printshellcmds: true
default-resources:
  # Your partition and account, if the cluster needs them (without them SLURM takes
  # its defaults). Keep the inner quotes: Snakemake reads these values as Python
  # expressions, so a bare all or open would be Python's built-ins, not names.
  # slurm_partition: "'compute'"
  # slurm_account: "'myproject'"
  mem_mb: 2000
  runtime: 60                    # minutes
