# The default sphlab study: `snakemake -j2` in the repo root. Every key is validated
# against config/schema.yaml before any job starts. The quick variant for CI is
# config/quick.yaml (`snakemake -j2 --configfile config/quick.yaml`), which sets every key.

# where everything goes (runs, analysis, figures, movies, report live below it)
results: results

# numba threads per simulation job (the rule's `threads`); -j2 then runs 2 jobs at once
threads_per_run: 1

# Martin & Moyce (1952) tables for the dam-break validation (see data/README.md)
experiment:
  surge: data/martin_moyce_1952_surge_table2.csv   # Table 2: Z = x_f / a against T = t sqrt(2g/a)
  height: data/martin_moyce_1952_height_table6.csv # Table 6: H = h / 2a against tau = t sqrt(g/a)
  gate_shift_T: 0.175                              # gate delay in T units (report shows raw and shifted)

# Sweeps: each is one scenario config, fixed overrides (`set`, dotted keys as for
# `sphlab run --set`) and a grid of parameters (name -> config key and literal values);
# the grid is the Cartesian product, expanded with snakemake.utils.Paramspace, so one
# path results/runs/<sweep>/<name>~<value>/... identifies one run.
sweeps:
  kappa_mu:                      # stability and behaviour against kappa and mu at a fixed dt
    config: config/scenarios/dam_break.yaml
    set:
      particles.n_particles: 2500
      time.dt: 1.0e-4            # fixed dt: the sound speed sqrt(kappa) sets the limit
      time.t_end: 1.0
      time.save_every: 100
    grid:
      kappa: {key: physics.kappa, values: [10.0, 100.0, 1000.0, 10000.0, 100000.0]}
      mu: {key: physics.mu, values: [0.001, 0.01, 0.1, 1.0, 10.0, 100.0, 1000.0]}
    movie: []
  beta:                          # energy lost at the walls
    config: config/scenarios/dam_break.yaml
    set:
      particles.n_particles: 2500
      time.t_end: 2.0
      time.save_every: 50
    grid:
      beta: {key: walls.beta, values: [0.0, 0.25, 0.5, 0.75, 1.0]}
    movie: [beta~0.75]           # the default dam break gets a movie
  mixing:                        # two fluids: heavy over light (top_bottom), side by side
    config: config/scenarios/dam_break.yaml
    set:
      particles.n_particles: 2500
      dam_break.width: 1.0
      dam_break.height: 0.5
      fluids: [{name: light, rho0: 1000.0}, {name: heavy, rho0: 1000.0}]
      time.t_end: 2.0
      time.save_every: 50
    grid:
      layout: {key: dam_break.layout, values: [top_bottom, side_by_side]}
      rho_heavy: {key: fluids.1.rho0, values: [1000.0, 2000.0, 4000.0]}
    movie: all
  resolution:                    # validation: the n^2 = 2 column of Martin & Moyce, 3 resolutions
    config: config/scenarios/dam_break.yaml
    set:
      domain: {xmin: 0.0, xmax: 1.0, ymin: 0.0, ymax: 0.4}
      dam_break.width: 0.1       # a; the front reaches the far wall (Z = 10) only after T = 3.3
      dam_break.height: 0.2      # 2a
      physics.kappa: 1000.0      # c = sqrt(kappa) = 32 m/s >= 10 x the surge speed 2 sqrt(2 g a) = 2.8 m/s
                                 # (the weakly-compressible rule Mach <= 0.1; kappa = 100 gives Mach 0.28)
      time.t_end: 0.8            # tau = 8 (Table 6 ends at tau = 7.4)
      time.save_every: 100
    grid:
      n: {key: particles.n_particles, values: [2000, 8000, 32000]}
    movie: []
    validation: true

  circle:                        # sloshing in a circular domain of radius R_max at (0, 0)
    config: config/scenarios/circle.yaml
    set:
      particles.n_particles: 2500
      time.t_end: 3.0
      time.save_every: 50
    grid:
      beta: {key: walls.beta, values: [0.75, 1.0]}
    movie: all

  showcase:                      # heavy balloon thrown into a shaken tank with obstacles
    config: config/scenarios/showcase.yaml
    set:
      particles.n_particles: 3000
      time.t_end: 2.0
      time.save_every: 50
    grid:
      shake: {key: forcing.shake_amplitude.0, values: [0.0, 3.0]}
    movie: all

  jet:                           # a jet fed by a source into a tank, N capped
    config: config/scenarios/jet.yaml
    set:
      particles.n_particles: 1250
      particles.max_particles: 4000
      jet.rate: 600.0
      time.t_end: 3.0
      time.save_every: 50
    grid:
      angle: {key: jet.angle, values: [-20.0, 80.0]}
    movie: all
  tunnel:                        # open-boundary water tunnel past a fixed cylinder
    config: config/scenarios/tunnel.yaml
    set:
      particles.n_particles: 2500
      particles.max_particles: 4000
      time.t_end: 3.0
      time.save_every: 50
    grid:
      inflow: {key: tunnel.inflow_speed, values: [1.0]}
    movie: all

figures:
  snapshot_run: beta/beta~0.75                # the run shown in the dam-break snapshots
  snapshot_times: [0.0, 0.2, 0.4, 0.8, 1.6]   # s, dam-break snapshots
  kappa_slice_mu: 0.1                          # energy curves by kappa at this mu
  mu_slice_kappa: 100.0                        # energy curves by mu at this kappa

movies:
  fps: 20
  max_frames: 120
