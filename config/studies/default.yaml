# The default study: `snakemake -j2` runs these sweeps (config/config.yaml names this
# file as `study`). A --configfile with its own `sweeps:` replaces them (README, "Your
# own study"); so does `--config study=<file>`.
#
# A sweep is one scenario config, fixed overrides (`set`, dotted keys as for
# `sphlab run --set`) and a grid of parameters (name -> config key and literal values,
# optional legend `label` and `unit`); the grid is the Cartesian product, expanded with
# snakemake.utils.Paramspace, so one path results/runs/<sweep>/<name>~<value>/...
# identifies one run. `kind` (sphlab.study.KINDS; default generic) decides its figures
# and its report section; `options` are the kind's; `snapshots` draws one run;
# `movie` lists the points that get a movie (or "all").
sweeps:
  kappa_mu:                      # stability and behaviour against kappa and mu at a fixed dt
    kind: stability
    config: config/scenarios/dam_break.yaml
    set:
      particles.n_particles: 2500
      time.dt: 1.0e-4            # fixed dt: the sound speed sqrt(kappa) sets the limit
      time.t_end: 1.0
      time.save_every: 100
    grid:
      kappa: {key: physics.kappa, values: [10.0, 100.0, 1000.0, 10000.0, 100000.0]}
      mu: {key: physics.mu, values: [0.001, 0.01, 0.1, 1.0, 10.0, 100.0, 1000.0]}
    options:
      kappa_slice_mu: 0.1        # energy curves by kappa at this mu
      mu_slice_kappa: 100.0      # energy curves by mu at this kappa
    movie: []
  beta:                          # energy lost at the walls
    kind: walls
    config: config/scenarios/dam_break.yaml
    set:
      particles.n_particles: 2500
      time.t_end: 2.0
      time.save_every: 50
    grid:
      beta: {key: walls.beta, values: [0.0, 0.25, 0.5, 0.75, 1.0]}
    movie: [beta~0.75]           # the default dam break gets a movie
    snapshots:                   # and snapshots
      point: beta~0.75
      times: [0.0, 0.2, 0.4, 0.8, 1.6]   # s
  mixing:                        # question (b): two fluids of different rest density
    kind: mixing                 # density formulation x layout x rest-density ratio
    config: config/scenarios/dam_break.yaml
    set:
      particles.n_particles: 4000  # spacing 0.011 m: 22 rows over the fill depth H
      domain: {xmin: 0.0, xmax: 2.0, ymin: 0.0, ymax: 0.5}
      dam_break.width: 2.0       # the fluid fills the tank's length (lock at x = 1 m)
      dam_break.height: 0.25     # fill depth H (m), free surface above
      physics.kappa: 1000.0      # c = 32 m/s >= 10 x the fastest current (Mach <= 0.1, as
                                 # the validation sweep); at kappa = 100 the light layer under
                                 # a heavy one collapses under either formulation (docs/two_fluids.md)
      fluids:                    # names by place: which one is heavy is the grid's rho1
        - {name: fluid 0 (bottom or left), rho0: 1000.0}
        - {name: fluid 1 (top or right), rho0: 1000.0}
      time.t_end: 2.0            # the slowest lock-exchange front (1:1.5) nears the end wall
      time.save_every: 100       # a frame every 0.0105 s
    grid:
      density: {key: physics.density, values: [seed, number_density], label: ""}
      layout: {key: dam_break.layout, values: [top_bottom, side_by_side], label: ""}
      # fluid 1 (top or right) heavier: heavy over light and the lock exchange; 250, lighter:
      # the stable control (light over heavy, 1:4) and the mirrored lock exchange
      rho1: {key: fluids.1.rho0, values: [250.0, 1000.0, 1500.0, 2000.0, 4000.0, 10000.0],
             label: fluid 1 rho0}
    options:
      interface_ratio: 4.0       # the density-field figure: first frames at this ratio
    movie: [density~number_density/layout~side_by_side/rho1~4000.0,
            density~seed/layout~side_by_side/rho1~4000.0]
  resolution:                    # validation: the n^2 = 2 column of Martin & Moyce, 3 resolutions
    kind: validation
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
  circle:                        # sloshing in a circular domain of radius R_max at (0, 0)
    kind: circle
    config: config/scenarios/circle.yaml
    set:
      particles.n_particles: 2500
      time.t_end: 3.0
      time.save_every: 50
    grid:
      beta: {key: walls.beta, values: [0.75, 1.0]}
    movie: all
  showcase:                      # heavy balloon thrown into a shaken tank with obstacles
    kind: showcase
    config: config/scenarios/showcase.yaml
    set:
      particles.n_particles: 3000
      time.t_end: 2.0
      time.save_every: 50
    grid:
      shake: {key: forcing.shake_amplitude.0, values: [0.0, 3.0], label: shake A, unit: m/s2}
    movie: all

  jet:                           # a jet fed by a source into a tank, N capped
    kind: open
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
    kind: open
    config: config/scenarios/tunnel.yaml
    set:
      particles.n_particles: 2500
      particles.max_particles: 4000
      time.t_end: 3.0
      time.save_every: 50
    grid:
      inflow: {key: tunnel.inflow_speed, values: [1.0]}
    movie: all
