# The sphlab study settings: `snakemake -j2` in the repo root. Every key is validated
# against config/schema.yaml before any job starts, and every point of every sweep is
# resolved with sphlab's config loader (a bad key or value fails `snakemake -n`).
#
# The sweeps are not here: they are in the study file named by `study`. A --configfile
# that has its own `sweeps:` replaces them (it is merged into this file, which has none),
# so `snakemake -j2 --configfile my_study.yaml` runs exactly the sweeps of my_study.yaml
# with the settings below unless it sets them too. The quick variant for CI is
# config/quick.yaml (`snakemake -j2 --configfile config/quick.yaml`).

# the sweeps of the study when no --configfile gives `sweeps:`
study: config/studies/default.yaml

# where everything goes (runs, analysis, figures, movies, report live below it)
results: results

# at most this many simulations in the study, counted from the grids before any point is
# resolved (checking a point takes about 5 ms at `snakemake -n`; Snakemake's DAG grows
# with the jobs): a 1000 x 1000 grid is refused at once, not after an hour
max_runs: 10000

# numba threads of a simulation job: ceil(N / particles_per_thread), N the particle slots
# of the run's plan (its initial particles; with sources, particles.max_particles or 1.5x
# the initial ones), capped by --cores
# (and by `max`, if set, e.g. on a cluster). The runs with the most particle-steps start
# first. 40,000: every run of the default study gets one thread, because on a 2-vCPU
# machine two one-thread runs side by side do more work than one run on both (2 threads
# give it 1.25-1.6x, docs/performance.md); on a machine whose cores scale, lower it.
threads:
  particles_per_thread: 40000
  max: null

# what a simulation job asks a scheduler for (Snakemake's mem_mb and runtime, SLURM's
# --mem and --time), from the run's resolved plan: mem_mb the memory the run is allowed
# for (1.5-2.2x its measured peak; at least 1000), runtime 5 minutes plus its
# particle-steps at `particle_steps_per_second` for one thread (Amdahl with a serial third
# for more: 1.5x at 2 threads, never above 3x; the slowest CPU measured ran the
# default study's runs at 1.3-2.9 M a thread; the default is below that, so that a slower
# node does not stop a job early), at most `max_runtime` minutes (a partition's limit;
# a run stopped there goes on from its checkpoint in the job's next attempt; `snakemake -n`
# names each run that needs more attempts, and the --retries it needs)
job_resources:
  particle_steps_per_second: 1000000
  max_runtime: null

# what each simulation may take: sphlab run's --max-steps, --max-memory-gb and
# --max-output-gb (null: sphlab run's defaults, 1e7 steps, 80 % of the node's RAM, 50 GB
# records); each is checked at `snakemake -n` (a null memory limit by each run, on its node)
run_limits:
  max_steps: null
  max_memory_gb: null
  max_output_gb: null

# wall seconds between restart checkpoints of each simulation (and one on SIGTERM, e.g. a
# SLURM time limit): run with --retries N (the SLURM profile sets it) and a killed job
# resumes from results/runs/<sweep>/<point>.nc.checkpoint, bit for bit
checkpoint_every: 600

# Martin & Moyce (1952) tables for the dam-break validation (see data/README.md)
experiment:
  surge: data/martin_moyce_1952_surge_table2.csv   # Table 2: Z = x_f / a against T = t sqrt(2g/a)
  height: data/martin_moyce_1952_height_table6.csv # Table 6: H = h / 2a against tau = t sqrt(g/a)
  gate_shift_T: 0.175                              # gate delay in T units (report shows raw and shifted)

# the movies of the sweeps' `movie:` points: frames per second, and at most this many
# frames (evenly spaced over the run's saved frames)
movies:
  fps: 20
  max_frames: 120
