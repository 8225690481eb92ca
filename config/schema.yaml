$schema: "https://json-schema.org/draft/2020-12/schema"
description: >-
  The sphlab study configuration (config/config.yaml with the sweeps of the `study` file,
  or of a --configfile). Every section has a default; `sweeps` replaces the study file's.
  Each sweep point is further resolved with sphlab's own config loader at DAG time.
type: object
additionalProperties: false
required: [sweeps]
properties:
  study:
    type: string
    default: config/studies/default.yaml
    description: YAML file whose `sweeps:` are the study when no --configfile gives `sweeps:`
  results:
    type: string
    default: results
    description: folder for every output (runs, analysis, figures, movies, report)
  max_runs:
    type: integer
    minimum: 1
    default: 10000
    description: at most this many simulations in the study, counted from the grids before any point is checked (each takes about 5 ms to check at snakemake -n, and Snakemake's DAG grows with them)
  threads:
    type: object
    additionalProperties: false
    default: {}
    description: numba threads of a simulation, ceil(N / particles_per_thread), capped by --cores
    properties:
      particles_per_thread:
        type: integer
        minimum: 1
        default: 40000
        description: particles per numba thread (N from particles.max_particles or n_particles)
      max:
        type: [integer, "null"]
        minimum: 1
        default: null
        description: at most this many threads per run (null - only --cores caps it)
  job_resources:
    type: object
    additionalProperties: false
    default: {}
    description: what a simulation job asks a scheduler for (mem_mb from the run's memory estimate, runtime from its particle-steps)
    properties:
      particle_steps_per_second:
        type: number
        exclusiveMinimum: 0
        default: 1000000
        description: particle-steps per second of one thread assumed for a job's runtime (minutes = 5 + particle-steps / rate / 60)
      max_runtime:
        type: [integer, "null"]
        minimum: 1
        default: null
        description: at most this many minutes per simulation job (null - no cap); a longer run resumes from its checkpoint in the next attempt
  run_limits:
    type: object
    additionalProperties: false
    default: {}
    description: what every simulation of the study may take (sphlab run's --max-steps, --max-memory-gb, --max-output-gb; null - sphlab run's default), checked at DAG time (a null memory limit by each run on its node)
    properties:
      max_steps:
        type: [integer, "null"]
        minimum: 1
        default: null
        description: at most this many time steps per run (null - 10,000,000)
      max_memory_gb:
        type: [number, "null"]
        exclusiveMinimum: 0
        default: null
        description: at most this much memory per run, GB (null - 80 % of the node's RAM or its cgroup limit)
      max_output_gb:
        type: [number, "null"]
        exclusiveMinimum: 0
        default: null
        description: a run record of at most this size, GB uncompressed (null - 50)
  checkpoint_every:
    type: number
    exclusiveMinimum: 0
    default: 600
    description: wall seconds between restart checkpoints of a simulation (and one on SIGTERM); a retried job resumes from its checkpoint
  experiment:
    type: object
    additionalProperties: false
    default: {}
    description: Martin & Moyce (1952) validation data (used by sweeps of kind validation)
    properties:
      surge: {type: string, default: data/martin_moyce_1952_surge_table2.csv, description: "CSV of Table 2 (T, Z)"}
      height: {type: string, default: data/martin_moyce_1952_height_table6.csv, description: "CSV of Table 6 (tau, H)"}
      gate_shift_T: {type: number, minimum: 0, default: 0.175, description: "gate delay in units of T"}
  movies:
    type: object
    additionalProperties: false
    default: {}
    description: movie settings
    properties:
      fps: {type: integer, minimum: 1, maximum: 60, default: 20, description: "frames per second"}
      max_frames: {type: integer, minimum: 2, default: 120, description: "at most this many frames per movie"}
  sweeps:
    type: object
    description: named sweeps; each expands to one run per grid point
    minProperties: 1
    propertyNames: {pattern: "^[a-z][a-z0-9_]*$"}
    additionalProperties:
      type: object
      additionalProperties: false
      required: [config, grid]
      properties:
        kind:
          type: string
          default: generic
          enum: [validation, stability, walls, mixing, circle, showcase, open, generic]
          description: what the sweep is (sphlab.study.KINDS) - its figures and report section
        config: {type: string, description: "scenario config file for `sphlab run`"}
        set:
          type: object
          default: {}
          description: fixed overrides, dotted keys as for `sphlab run --set`
        grid:
          type: object
          description: swept parameters, name -> {key, values}
          minProperties: 1
          propertyNames: {pattern: "^[a-z][a-z0-9_]*$"}
          additionalProperties:
            type: object
            additionalProperties: false
            required: [key, values]
            properties:
              key: {type: string, description: "dotted config key the values go to"}
              values:
                type: array
                minItems: 1
                description: literal values of the parameter
                items: {type: [number, string]}
              label: {type: string, description: "legend text of the parameter (default its name; empty - the value alone)"}
              unit: {type: string, description: "unit shown after the value in legends"}
        options:
          type: object
          default: {}
          description: options of the sweep's kind (stability - kappa_slice_mu, mu_slice_kappa; mixing - interface_ratio; generic - metric)
        snapshots:
          type: object
          additionalProperties: false
          required: [point, times]
          description: snapshots of one run of the sweep (a figure `snapshots`)
          properties:
            point: {type: string, description: "the point, e.g. beta~0.75"}
            times:
              type: array
              minItems: 1
              maxItems: 16
              items: {type: number, minimum: 0}
              description: times (s) of the snapshots (one panel each, at most 16)
        movie:
          description: grid points that get a movie ("all", or a list of paths like beta~0.75)
          default: []
          oneOf:
            - {type: string, enum: [all]}
            - {type: array, items: {type: string}}
