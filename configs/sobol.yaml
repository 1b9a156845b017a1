# Variance-based (Sobol) sensitivity of the reference pump: Saltelli's scheme over six control-side
# parameters (+-20 % of the base values), first, total and second-order indices, on the thesis'
# 0 -> 3000 rpm in 50 s ramp.  N (2k + 2) = 1024 x 14 = 14 336 runs, about a minute on 2 cores
# (~0.9 GB of time series): enough that the total-order (ST) CIs of the leading factors on the
# regulated pressure are narrower than 0.1.
# Then:  vdop-doe analyze results/sobol   (sensitivity.parquet, convergence.parquet,
#        sensitivity_timeseries.parquet, sensitivity.rrd)
# Growing samples to 2048 with the same seed reuses all 14 336 finished runs.
name: sobol
description: Sobol indices (Saltelli) of spool, ring, jet and hole parameters on the 0 -> 3000 rpm ramp
pump: pumps/reference.yaml
scenario:
  profile: {kind: ramp, start_rpm: 0, end_rpm: 3000, duration_s: 50}
  output_rate_hz: 10
factors:
  spool.spring_rate: {range: [3200.0, 4800.0]}        # base 4000 N/m
  spool.precompression: {range: [6.78e-3, 10.17e-3]}  # base 8.475e-3 m
  ring.spring_rate: {range: [1.6e4, 2.4e4]}           # base 2.0e4 N/m
  ring.precompression: {range: [1.6e-3, 2.4e-3]}      # base 2.0e-3 m
  orifice.diameter: {range: [0.96e-3, 1.44e-3]}       # base 1.2e-3 m
  valve.hole_diameter: {range: [1.2e-3, 1.8e-3]}      # base 1.5e-3 m
design: {name: saltelli, samples: 1024, second_order: true}
seed: 20131
jobs: -1
solver: fast                 # compiled solver (model/fast.py); tested within 0.5 % pu of the reference
timeout_s: 300
