# Does a tank at rest stay at rest? (docs/tank_at_rest.md)
#   snakemake -j2 --config study=config/studies/tank_at_rest.yaml results=results/tank
# A box-wide column of water (1 m x 0.4 m, N = 2,500, 32 rows) released from its lattice,
# 3 s, over kappa x mu. The energy check is off so that a run gaining energy goes on and
# its growth shows; the heat map is KE(t_end) / max KE: small where the start-up slosh has
# died away, near 1 where the method gains energy from rest. 9 runs, under a minute.
sweeps:
  tank:
    config: config/scenarios/dam_break.yaml
    set:
      dam_break.width: 1.0       # the column fills the box's width: water at rest
      dam_break.height: 0.4
      particles.n_particles: 2500
      time.t_end: 3.0
      time.save_every: 100
      stability.max_energy_growth: null
    grid:
      kappa: {key: physics.kappa, values: [100.0, 300.0, 1000.0], unit: m2 s-2}
      mu: {key: physics.mu, values: [0.03, 0.1, 0.2]}
    options:
      metric: kinetic_end_over_max
    movie: [kappa~1000.0/mu~0.1]
    snapshots:
      point: kappa~1000.0/mu~0.1
      times: [0.0, 1.0, 2.0, 3.0]   # s
