# Default local profile: `snakemake --profile config/profiles/local`
cores: 2
printshellcmds: true
keep-going: false
rerun-incomplete: true
latency-wait: 5
