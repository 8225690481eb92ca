# SLURM profile: `snakemake --profile config/profiles/slurm`
# needs: pip install snakemake-executor-plugin-slurm (in the [workflow] extra)
executor: slurm
jobs: 100
latency-wait: 60
rerun-incomplete: true
retries: 2                      # a job killed at its time limit resumes from its checkpoint
printshellcmds: true
default-resources:
  slurm_partition: "compute"     # set to your cluster's partition
  slurm_account: ""              # set to your account if the cluster needs one
  mem_mb: 2000
  runtime: 60                    # minutes
