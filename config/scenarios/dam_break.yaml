# Dam break: a column of water in the lower-left corner of the unit box, released at t = 0.
# Every key is optional (defaults shown); override any with --set key=value.
scenario: dam_break
domain: {xmin: 0.0, xmax: 1.0, ymin: 0.0, ymax: 1.0}   # m
fluids:
  - {name: water, rho0: 1000.0}                         # kg m-3
physics:
  kappa: 100.0            # p = kappa (rho - rho0); sound speed sqrt(kappa) = 10 m/s
  mu: 0.1                 # viscosity of the pairwise term (seed Eq. 3)
  gravity: [0.0, -9.81]   # m s-2
walls:
  beta: 0.75              # normal velocity kept (and reversed) at a wall bounce
particles:
  n_particles: 2500       # target count; or give `spacing` (m)
  spacing: null
  h: null                 # absolute smoothing length (m); null = h_factor x spacing
  h_factor: 1.3           # Bindel's lattice h/1.3; >= 1.4 gains energy (README)
  mass: normalize         # or `seed` (m = rho0 A / N)
time:
  t_end: 1.0              # s
  dt: null                # s; null = default_dt (CFL-type, see README)
  cfl: 0.25
  save_every: 50          # steps between saved frames
stability:
  max_density_ratio: 3.0  # unstable when some rho/rho0 exceeds this
  max_energy_growth: 1.5  # unstable when the total energy exceeds 1.5 x initial
  energy_every: 10        # steps between energy checks (the others run every step)
dam_break:
  width: 0.5              # m
  height: 0.8             # m
  layout: single          # single | top_bottom | side_by_side (needs two fluids)
