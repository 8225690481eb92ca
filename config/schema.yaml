$schema: "https://json-schema.org/draft/2020-12/schema"
description: The sphlab study configuration (config/config.yaml, config/quick.yaml).
type: object
additionalProperties: false
required: [results, threads_per_run, experiment, sweeps, figures, movies]
properties:
  results:
    type: string
    description: folder for every output (runs, analysis, figures, movies, report)
  threads_per_run:
    type: integer
    minimum: 1
    description: numba threads per simulation job
  experiment:
    type: object
    additionalProperties: false
    required: [surge, height, gate_shift_T]
    description: Martin & Moyce (1952) validation data
    properties:
      surge: {type: string, description: "CSV of Table 2 (T, Z)"}
      height: {type: string, description: "CSV of Table 6 (tau, H)"}
      gate_shift_T: {type: number, minimum: 0, description: "gate delay in units of T"}
  sweeps:
    type: object
    description: named sweeps; each expands to one run per grid point
    required: [kappa_mu, beta, mixing, resolution, circle, showcase, jet, tunnel]
    propertyNames: {pattern: "^[a-z][a-z0-9_]*$"}
    additionalProperties:
      type: object
      additionalProperties: false
      required: [config, set, grid, movie]
      properties:
        config: {type: string, description: "scenario config file for `sphlab run`"}
        set:
          type: object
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
        movie:
          description: grid points that get a movie ("all", or a list of paths like beta~0.75)
          oneOf:
            - {type: string, enum: [all]}
            - {type: array, items: {type: string}}
        validation:
          type: boolean
          description: compare these runs with the Martin & Moyce data
  figures:
    type: object
    additionalProperties: false
    required: [snapshot_run, snapshot_times, kappa_slice_mu, mu_slice_kappa]
    properties:
      snapshot_run: {type: string, pattern: "^[a-z][a-z0-9_]*/.+$", description: "sweep/point of the run in the dam-break snapshots"}
      snapshot_times:
        type: array
        minItems: 1
        items: {type: number, minimum: 0}
        description: times (s) of the dam-break snapshots
      kappa_slice_mu: {type: number, description: "mu of the energy-by-kappa figure"}
      mu_slice_kappa: {type: number, description: "kappa of the energy-by-mu figure"}
  movies:
    type: object
    additionalProperties: false
    required: [fps, max_frames]
    properties:
      fps: {type: integer, minimum: 1, maximum: 60, description: "frames per second"}
      max_frames: {type: integer, minimum: 2, description: "at most this many frames per movie"}
