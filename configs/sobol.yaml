# Variance-based (Sobol) sensitivity of the reference pump: Saltelli's scheme over six control-side
# parameters (+-20 % of the base values), first, total and second-order indices, on the thesis'
# 0 -> 3000 rpm in 50 s ramp.  N (2k + 2) = 1024 x 14 = 14 336 runs: enough that the total-order
# (ST) CIs of the leading factors on the regulated pressure are narrower than 0.1.  Measured with
# `vdop-doe run configs/sobol.yaml --jobs 1 --out /tmp/...` (one worker, 2-core dev machine): 25 s,
# and the folder holds ~280 MB: time series 242 MB (~17 kB a run), study.rrd 34 MB (200 runs
# overlaid and the bands; it does not grow with more runs), runs.parquet + design.parquet 3 MB.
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
  spool.spring_rate: {scale_range: [0.8, 1.2]}
  spool.precompression: {scale_range: [0.8, 1.2]}
  ring.spring_rate: {scale_range: [0.8, 1.2]}
  ring.precompression: {scale_range: [0.8, 1.2]}
  orifice.diameter: {scale_range: [0.8, 1.2]}
  valve.hole_diameter: {scale_range: [0.8, 1.2]}
design: {name: saltelli, samples: 1024, second_order: true}
seed: 20131
jobs: -1
solver: fast                 # compiled solver (model/fast.py); tested within 0.5 % pu of the reference
timeout_s: 300
